// The solver pipeline: build the problem, start values, robust refinement,
// residual test, final refinement, covariance and status per transponder.

#include "lprcal/solve.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <numeric>

#include "ambiguity.h"
#include "block_system.h"
#include "consistency.h"
#include "continuous_trajectory.h"
#include "levenberg_marquardt.h"
#include "lprcal/error.h"
#include "multilateration.h"
#include "objectives.h"
#include "problem.h"
#include "range_calibration.h"
#include "range_series.h"
#include "reflection_test.h"
#include "second_place.h"
#include "start_values.h"
#include "uncertainty.h"
#include "unexplained_cycles.h"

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

// The shorter side's loss scale in the screening refinements, in multiples of
// the loss scale (RobustLoss::shorter_scale). Measured on the real-world
// table (docs/solver.md, "Accuracy with every effect on"): seed site seed 5
// converges with it, refused without; 3-5 is the range the loss was designed
// for, 4 the one measured.
constexpr double kScreenShorterScaleFactor = 4.0;

// The LM options of solve()'s refinements of the whole drive.
internal::LmOptions refinement_lm_options(const SolveOptions& options) {
  internal::LmOptions lm;
  lm.max_iterations = options.max_iterations;
  lm.function_tolerance = options.function_tolerance;
  lm.parameter_tolerance = options.parameter_tolerance;
  lm.settle_outlying_cycles = true;
  return lm;
}

// Refines with `objective` over the allowed ranges. The screening passes use
// the robust range objective whatever the user chose, one-sided; the final
// pass uses the chosen objective and loss, symmetric: the one-sided loss is
// biased short on the Gaussian core of the noise, and a final estimate
// without an offset to take that up bends the geometry to it.
internal::LmResult run_refinement(
    const Problem& problem, const SolveOptions& options, Objective objective, Loss loss,
    const std::vector<char>& allowed, double sigma, State* state, std::string* solver_name,
    bool one_sided = false, internal::LossCurvature curvature = internal::LossCurvature::kIrls) {
  const internal::LmOptions lm = refinement_lm_options(options);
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
  internal::RobustLoss robust{loss, options.loss_scale_sigmas * sigma};
  if (one_sided) {
    robust.shorter_scale = kScreenShorterScaleFactor * robust.scale;
  }
  const internal::RangeObjective range_objective(problem, robust, solver.workers(), curvature);
  if (curvature == internal::LossCurvature::kSecondOrder) {
    const internal::RangeObjective irls(problem, robust, solver.workers());
    return internal::levenberg_marquardt(problem, active, range_objective, solver, lm, state,
                                         &irls);
  }
  return internal::levenberg_marquardt(problem, active, range_objective, solver, lm, state);
}

// The allowed ranges' residuals of the active cycles and transponders, in
// drive order, with their observations. Each thread takes a stretch of the
// drive; the stretches are joined in order.
struct Residuals {
  std::vector<int> obs;
  std::vector<double> magnitude;  // |predicted - measured|
};
Residuals allowed_residuals(const Problem& problem, const State& state,
                            const std::vector<char>& allowed, int threads) {
  internal::WorkerPool pool(internal::cycle_pass_threads(threads, problem.num_cycles()));
  std::vector<Residuals> stretch(static_cast<std::size_t>(pool.size()));
  pool.run(problem.num_cycles(), [&](int worker, int begin, int end) {
    Residuals& mine = stretch[static_cast<std::size_t>(worker)];
    for (int k = begin; k < end; ++k) {
      if (state.position_active[k] == 0) {
        continue;
      }
      for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
        if (allowed[o] != 0 && state.transponder_active[problem.obs[o].transponder] != 0) {
          mine.obs.push_back(o);
          mine.magnitude.push_back(
              std::abs(internal::predicted_range(problem, state, problem.obs[o], k) -
                       problem.obs[o].range_m));
        }
      }
    }
  });
  Residuals residuals = std::move(stretch[0]);
  for (std::size_t w = 1; w < stretch.size(); ++w) {
    residuals.obs.insert(residuals.obs.end(), stretch[w].obs.begin(), stretch[w].obs.end());
    residuals.magnitude.insert(residuals.magnitude.end(), stretch[w].magnitude.begin(),
                               stretch[w].magnitude.end());
  }
  return residuals;
}

// The larger of the stated sigma and a robust estimate from the magnitudes.
double robust_sigma(double sigma, std::vector<double> magnitudes) {
  if (magnitudes.empty()) {
    return sigma;
  }
  std::nth_element(magnitudes.begin(), magnitudes.begin() + magnitudes.size() / 2,
                   magnitudes.end());
  return std::max(sigma, 1.4826 * magnitudes[magnitudes.size() / 2]);
}

// The larger of the stated sigma and a robust estimate from the allowed ranges' residuals.
double residual_sigma(const Problem& problem, const State& state, double sigma,
                      const std::vector<char>& allowed, int threads) {
  return robust_sigma(sigma, allowed_residuals(problem, state, allowed, threads).magnitude);
}

// Residual test: ranges far from the fitted geometry (multipath, gross errors)
// are rejected. The scale is the larger of the stated sigma and a robust
// estimate, so a site with a pessimistic sigma is not over-pruned either.
// The residuals are computed once for both (twice was 40 ms a test on the port).
int reject_outliers(const Problem& problem, const State& state, double sigma, double reject_sigmas,
                    int threads, std::vector<char>* allowed) {
  const Residuals residuals = allowed_residuals(problem, state, *allowed, threads);
  const double limit = reject_sigmas * robust_sigma(sigma, residuals.magnitude);
  int rejected = 0;
  for (std::size_t r = 0; r < residuals.obs.size(); ++r) {
    if (residuals.magnitude[r] > limit) {
      (*allowed)[static_cast<std::size_t>(residuals.obs[r])] = 0;
      ++rejected;
    }
  }
  return rejected;
}

// Whether `moved` cycles, each placed again by a robust fit to its own
// ranges, are more than a thousandth of the drive's placed cycles and worth
// a screening of the whole drive; fewer hardly move the transponders they
// see, and the next refinement takes them up.
bool worth_a_screening(int moved, const State& state) {
  const auto placed = std::count_if(state.position_active.begin(), state.position_active.end(),
                                    [](char active) { return active != 0; });
  return 1000LL * moved > placed;
}

// Unknowns left with too few ranges are taken out. A position needs three: with
// two it has two mirror solutions and, exactly determined, says nothing about
// the transponders; and lines of sight that cross (lines_of_sight_cross).
// A free transponder needs three (fewer determine nothing and make the system
// singular).
void deactivate_underdetermined(const Problem& problem, const std::vector<char>& allowed,
                                int threads, State* state) {
  // Each cycle's test reads the transponders and writes only its own entry:
  // the cycles are split over the threads, their counts summed after.
  internal::WorkerPool pool(internal::cycle_pass_threads(threads, problem.num_cycles()));
  const auto workers = static_cast<std::size_t>(pool.size());
  std::vector<std::vector<int>> per_transponder_of(workers);
  std::vector<char> changed_by(workers, 0);
  for (int pass = 0; pass < 3; ++pass) {
    pool.run(problem.num_cycles(), [&](int worker, int begin, int end) {
      std::vector<int>& per_transponder = per_transponder_of[static_cast<std::size_t>(worker)];
      per_transponder.assign(problem.num_transponders(), 0);
      char& changed = changed_by[static_cast<std::size_t>(worker)];
      changed = 0;
      for (int k = begin; k < end; ++k) {
        if (state->position_active[k] == 0) {
          continue;
        }
        int count = 0;
        for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
          if (allowed[o] != 0 && state->transponder_active[problem.obs[o].transponder] != 0) {
            ++count;
          }
        }
        if (count < 3 || !internal::lines_of_sight_cross(problem, allowed, *state, k)) {
          state->position_active[k] = 0;
          changed = 1;
          continue;
        }
        for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
          if (allowed[o] != 0) {
            ++per_transponder[problem.obs[o].transponder];
          }
        }
      }
    });
    // A pass that takes nothing out leaves the next one the same question.
    bool changed = std::find(changed_by.begin(), changed_by.end(), 1) != changed_by.end();
    for (int t = 0; t < problem.num_transponders(); ++t) {
      int ranges = 0;
      for (const std::vector<int>& per_transponder : per_transponder_of) {
        ranges += per_transponder[static_cast<std::size_t>(t)];
      }
      if (state->transponder_active[t] != 0 && !problem.fully_known(t) && ranges < 3) {
        state->transponder_active[t] = 0;
        changed = true;
      }
    }
    if (!changed) {
      break;
    }
  }
}

}  // namespace

namespace {

internal::ConsistencyReport residual_consistency(const Problem& problem, const Site& site,
                                                 const State& state,
                                                 const std::vector<char>& allowed) {
  internal::ConsistencyOptions consistency_options;
  consistency_options.range_sigma_m = site.range_sigma_m;
  return internal::check_consistency(problem, state, allowed, consistency_options);
}

// Start values in the frame the priors give: a short drive over a surveyed
// site may see too few transponders together, from too little of a curve,
// for the blind start (start_values.h) to grow a reconstruction, but every
// transponder with a position (prior or known) is an anchor already. Each
// cycle is placed by the anchors it ranges, then each other transponder by
// the placed cycles. No alignment is needed: the result is in the frame.
internal::StartResult start_from_priors(const Problem& problem, const std::vector<char>& allowed,
                                        double sigma, State* state) {
  internal::StartResult result;
  state->resize(problem);
  const internal::RobustLoss loss{Loss::kCauchy, std::max(3.0 * sigma, 0.05)};
  for (int t = 0; t < problem.num_transponders(); ++t) {
    if (problem.fixed[t][0] && problem.fixed[t][1]) {
      state->transponder[t] = problem.known[t];
      state->transponder_active[t] = 1;
    }
  }
  for (int k = 0; k < problem.num_cycles(); ++k) {
    const std::vector<internal::Anchor> anchors =
        internal::anchors_from_transponders(problem, *state, k, allowed);
    if (anchors.size() < 3) {
      continue;
    }
    const internal::LocatedPoint located = internal::locate_point(anchors, loss);
    if (located.ok) {
      state->position[k] = located.best.point;
      state->position_active[k] = 1;
      ++result.cycles_located;
    }
  }
  std::vector<std::vector<int>> by_transponder(problem.num_transponders());
  for (int o = 0; o < problem.num_obs(); ++o) {
    if (allowed[o] != 0) {
      by_transponder[problem.obs[o].transponder].push_back(o);
    }
  }
  for (int t = 0; t < problem.num_transponders(); ++t) {
    if (state->transponder_active[t] != 0) {
      ++result.transponders_located;
      continue;
    }
    const std::vector<internal::Anchor> anchors =
        internal::anchors_from_positions(problem, *state, by_transponder[t]);
    if (anchors.size() < 3) {
      continue;
    }
    const internal::LocatedPoint located = internal::locate_point(anchors, loss);
    if (located.ok) {
      state->transponder[t] = located.best.point;
      state->transponder_active[t] = 1;
      ++result.transponders_located;
    }
  }
  result.ok = result.cycles_located > 0;
  result.message = result.ok ? "" : "no cycle ranges three transponders with a prior";
  // In the frame by construction; the mirror image is not an alternative.
  result.alignment.rms_m = 0.0;
  result.alignment.other_mirror_rms_m = 1e300;
  return result;
}

bool has_priors(const Problem& problem) {
  for (int t = 0; t < problem.num_transponders(); ++t) {
    if (problem.has_prior(t, 0) || problem.has_prior(t, 1)) {
      return true;
    }
  }
  return false;
}

// Function tolerance of the screening refinements. They only decide which
// ranges the residual test rejects and which cycles are placed again; the
// final refinement runs to the caller's tolerance from their result.
constexpr double kScreenFunctionTolerance = 1e-6;

// How far, in range sigmas, a cycle, its transponders or its neighbours must
// have moved since the reflection test judged it to be judged again.
constexpr double kRetestTolerance = 0.1;

// One pass of the pipeline from the start values of `attempt` on.
struct Attempt {
  State state;
  std::vector<char> allowed;
  Summary summary;
  bool start_exhausted = false;  // no further seed block: stop retrying
  internal::ConsistencyReport consistency;
  bool consistency_tested = false;  // on this state and these ranges
  // Share of the cycles the refined reconstruction leaves unexplained;
  // infinite where no refinement converged to be counted.
  double unexplained_share = std::numeric_limits<double>::infinity();
};

Attempt run_attempt(const Problem& problem, const Site& site, const SolveOptions& options,
                    int attempt, bool check_residuals, internal::BlockCachePtr* cache,
                    const std::function<void(const char*, double)>& report,
                    const State* warm_start = nullptr) {
  const double sigma = site.range_sigma_m;
  Attempt result;
  Summary& summary = result.summary;
  State& state = result.state;
  std::vector<char>& allowed = result.allowed;
  // Ranges the series filter took for multipath never enter, not even the start.
  std::vector<char> base_allowed(problem.num_obs(), 1);
  for (int o = 0; o < problem.num_obs(); ++o) {
    base_allowed[o] = problem.multipath[o] != 0 ? 0 : 1;
  }
  allowed = base_allowed;
  const auto started = std::chrono::steady_clock::now();
  report("start values", 0.0);
  internal::StartOptions start_options;
  start_options.range_sigma_m = sigma;
  start_options.threads = options.threads;
  start_options.attempt = attempt;
  start_options.fit_scale = site.range_scale;
  internal::StartResult start;
  if (warm_start != nullptr) {
    // A converged reconstruction of an earlier pass, already in the frame of
    // the known coordinates.
    state = *warm_start;
    // A warm start inherits the cycles its reconstruction never placed: the
    // blind start leaves a cycle out where too few of its ranges fit, and no later
    // pass that refines the reconstruction places it again (seed site seed 2 with
    // every effect: all 16 cycles its last pass left unexplained, refused at 3 %,
    // were such cycles, most at the end of the drive where bursts of multipath on
    // six transponders overlap; the count of unexplained cycles placed them from
    // their ranges alone, where the reflections agree). Each is placed from
    // the transponders it ranges; the screening and every test after it then
    // judge it as any other cycle.
    internal::locate_missing_positions(problem, allowed, sigma, &state, false, options.threads);
    start.ok = true;
    start.alignment.rms_m = 0.0;
    start.alignment.other_mirror_rms_m = 1e300;
  } else {
    start = internal::compute_start_values(problem, allowed, start_options, &state, cache);
  }
  result.start_exhausted = start.no_further_seed;
  const double frame_limit = 3.0 * site.tolerance_m;
  // A blind start that failed, or that grew a reconstruction the priors do
  // not fit (a short drive can), gives way to the start in the priors' frame.
  if (has_priors(problem) && (!start.ok || start.alignment.rms_m > frame_limit)) {
    start = start_from_priors(problem, allowed, sigma, &state);
  }
  summary.start_seconds = seconds_since(started);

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
                  "best %s): the drive could not be reconstructed reliably",
                  checked.alignment.rms_m,
                  checked.alignment.scaled ? "similarity" : "rigid motion");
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
    deactivate_underdetermined(problem, allowed, options.threads, &state);
    const State start_state = state;
    report("screening", 0.3);
    const auto refine_started = std::chrono::steady_clock::now();
    SolveOptions screen_options = options;
    screen_options.function_tolerance =
        std::max(options.function_tolerance, kScreenFunctionTolerance);
    // One-sided (kScreenShorterScaleFactor): what the screening settles on
    // decides which ranges the residual test rejects, and a position fitted
    // to a reflection leaves its clean ranges too short. Not over priors, for
    // the reason the reflection test below gives: a prior held 1 m off was
    // absorbed (PriorSolve.APriorFarOffTheRangesIsNamed).
    const bool one_sided_screen = !has_priors(problem);
    // By the loss's curvature with the IRLS fallback, as the final refinement:
    // IRLS's model predicted about half of what the steps of the port's first
    // screening gained (16 iterations at gains of 1.5-2.5). Measured with the
    // held-back cycles of levenberg_marquardt, without which it was slower
    // (docs/performance.md).
    auto screen = [&]() {
      return run_refinement(problem, screen_options, Objective::kRange, Loss::kCauchy, allowed,
                            sigma, &state, &summary.linear_solver, one_sided_screen,
                            internal::LossCurvature::kSecondOrder);
    };
    internal::LmResult lm = screen();
    // A transponder trapped in its mirror image is a local minimum no descent leaves.
    const double flip_scale = options.loss_scale_sigmas * sigma;
    if (lm.termination != TerminationType::kFailure &&
        internal::flip_mirrored_transponders(problem, allowed, flip_scale, &state,
                                             options.threads) > 0) {
      screen();
    }
    report("residual test", 0.6);
    summary.ranges_rejected =
        reject_outliers(problem, state, sigma, options.reject_sigmas, options.threads, &allowed);
    // Multipath takes a few per cent of a transponder's ranges; losing a quarter
    // means the transponder itself is misplaced. Place it afresh and test again.
    constexpr double kMisplacedShare = 0.25;
    if (internal::relocate_mostly_rejected(problem, allowed, kMisplacedShare, flip_scale, &state) >
        0) {
      allowed = base_allowed;
      screen();
      summary.ranges_rejected =
          reject_outliers(problem, state, sigma, options.reject_sigmas, options.threads, &allowed);
    }
    // A cycle that lost a quarter of its ranges sits in a wrong local minimum
    // that its remaining ranges happen to fit; place it by consensus. Each is
    // placed by a robust fit to its ranges, so where they are a thousandth of
    // the drive or fewer (the port: 26 of 200 000; hall, loop and seed with
    // every effect 0.15-1 %, screened as before) the transponders they see
    // hardly move for them: their ranges are tested again where they are
    // placed, and the reflection test's screening or the final refinement
    // takes them up, rather than a screening of the whole drive for them
    // (3 iterations, 0.4 s on the port).
    constexpr double kMisplacedCycleShare = 0.25;
    const int relocated = internal::relocate_mostly_rejected_positions(
        problem, &allowed, kMisplacedCycleShare, flip_scale, &state, options.threads);
    if (relocated > 0) {
      if (worth_a_screening(relocated, state)) {
        screen();
      }
      summary.ranges_rejected =
          reject_outliers(problem, state, sigma, options.reject_sigmas, options.threads, &allowed);
    }
    // Reflections only lengthen a range: a cycle placed where a reflection
    // fits and a clean range does not is placed again, the whole drive
    // screened after the first round, and what changed tested again until
    // no cycle moves. Not over priors: a prior held wrong (a moved
    // transponder) makes its ranges look like reflections on one side of
    // it, the cycles are placed to fit the prior, and the prior check after
    // the solve no longer sees it
    // (PriorSolve.APriorFarOffTheRangesIsNamed).
    internal::ReflectionTestOptions reflection;
    reflection.long_sigmas = options.reject_sigmas;
    reflection.threads = options.threads;
    const int kReflectionRounds = has_priors(problem) ? 0 : 3;
    std::vector<char> test_again;  // after the first round: what the screening changed
    for (int round = 0; round < kReflectionRounds; ++round) {
      reflection.sigma_m = residual_sigma(problem, state, sigma, allowed, options.threads);
      const State tested = state;
      const std::vector<char> tested_allowed = allowed;
      const int moved = internal::place_cycles_one_sided(problem, reflection, &allowed, &state,
                                                         round == 0 ? nullptr : &test_again);
      if (moved == 0) {
        break;
      }
      // The first round's moves are the reflections the start fitted, and the
      // drive is screened on them where they are more than a thousandth of
      // it (hall, loop and seed with every effect: 0.1-5 % in each pass).
      // Each moved cycle sits at the fit of the ranges it explains; on the
      // port (185 cycles of 200 000, median 0.77 m) and the terminal the final
      // refinement takes them up, as it takes up the retest rounds' (the
      // screening was 2-3 iterations, 0.3-0.4 s on the port).
      //
      // A retest round judges only what that screening changed and moves a
      // few cycles by centimetres (the port: 13, then 17, median 5 cm), each
      // already at the fit of the ranges it explains. Screening the whole
      // drive again for them took 5 iterations each (0.7 s on the port) and
      // moved no row of the real-world table beyond its fourth digit; the
      // final refinement takes them up (docs/performance.md).
      if (round == 0 && worth_a_screening(moved, state)) {
        screen();
      }
      summary.ranges_rejected =
          reject_outliers(problem, state, sigma, options.reject_sigmas, options.threads, &allowed);
      // A cycle whose ranges, placement and transponders are where the test
      // left them would be judged as it was (its moves included, which
      // changed its placement).
      test_again = internal::cycles_to_test_again(problem, tested, tested_allowed, state, allowed,
                                                  kRetestTolerance * sigma);
    }
    deactivate_underdetermined(problem, allowed, options.threads, &state);
    report("final refine", 0.75);
    if (options.objective == Objective::kSeed) {
      // The paper's F is minimised from the start values, on the ranges the
      // screening kept (the paper smoothed multipath away before its Newton).
      state.transponder = start_state.transponder;
      state.position = start_state.position;
    }
    // From the screened survey, near its minimum: the loss's own curvature
    // (objectives.h, LossCurvature), IRLS from a step it overstates, ends it in
    // fewer iterations at the same survey.
    lm = run_refinement(problem, options, options.objective, options.loss, allowed, sigma, &state,
                        &summary.linear_solver, /*one_sided=*/false,
                        internal::LossCurvature::kSecondOrder);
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
    const internal::UnexplainedCycles cycles =
        internal::count_unexplained_cycles(problem, state, sigma);
    summary.unexplained_cycle_share = cycles.share();
    result.unexplained_share = cycles.share();
    if (cycles.refused()) {
      char detail[200];
      std::snprintf(detail, sizeof detail,
                    "%.0f %% of the cycles with three or more ranges fit no position of the "
                    "reconstruction: it is not a consistent survey of this drive",
                    100.0 * summary.unexplained_cycle_share);
      summary.termination = TerminationType::kNoConvergence;
      summary.message = detail;
    }
  }
  // A wrong basin can pass the test above: it explains its cycles with a
  // geometry that is wrong everywhere by a little (a scale, a bent frame).
  // The structure of the residuals tells it (run_attempts then tries the next
  // start; solve() refuses what is reported). Not on ranges still to be
  // calibrated: their offset and scale leave structured residuals in a right
  // geometry too.
  if (check_residuals && summary.termination == TerminationType::kConvergence) {
    result.consistency = residual_consistency(problem, site, state, allowed);
    result.consistency_tested = true;
  }

  return result;
}

// The attempts of the pipeline on one problem: the first that converges with
// consistent residuals, else the first that converges, else the first
// that was refined (refused after it), else the first attempt's result with
// its reason.
Attempt run_attempts(const Problem& problem, const Site& site, const SolveOptions& options,
                     const ProgressCallback& progress, const std::string& pass,
                     bool check_residuals, double* start_seconds,
                     const State* previous_pass = nullptr) {
  // A start grown from the wrong corner of the drive can settle in a wrong but
  // self-consistent reconstruction, which the consistency test refuses; the
  // next attempt grows from a seed block elsewhere. The first attempt's
  // reason is kept if none succeeds.
  // After them, where an earlier pass converged on less corrected ranges, one
  // more attempt refines its reconstruction instead of a blind start: at 10 %
  // multipath the blind start grows a wrong cluster often enough that all
  // three attempts of a pass can fail after the pass before succeeded (loop
  // seed 4 with every effect: the offset pass converged, all three blind
  // starts of the pass with the scale misfit the known coordinates by 4-15 m).
  constexpr int kAttempts = 3;
  internal::BlockCachePtr cache;
  Attempt chosen;
  int chosen_rank = -1;
  const int attempts = previous_pass != nullptr ? kAttempts + 1 : kAttempts;
  for (int attempt = 0; attempt < attempts; ++attempt) {
    const bool warm = attempt == kAttempts;
    auto report = [&](const char* stage, double fraction) {
      if (progress) {
        progress(pass + (attempt == 0 ? std::string(stage)
                                      : std::string(stage) + " (attempt " +
                                            std::to_string(attempt + 1) + ")"),
                 0.9 * fraction);
      }
    };
    Attempt result = run_attempt(problem, site, options, attempt, check_residuals, &cache, report,
                                 warm ? previous_pass : nullptr);
    *start_seconds += result.summary.start_seconds;
    if (result.start_exhausted) {
      if (previous_pass != nullptr && attempt < kAttempts) {
        attempt = kAttempts - 1;  // on to the earlier pass's reconstruction
        continue;
      }
      break;
    }
    // An inconsistent reconstruction is kept only while nothing better
    // comes: the calibration passes build on a converged one, and the final
    // test in solve() refuses it if it is what is reported.
    const bool converged = result.summary.termination == TerminationType::kConvergence;
    // Below those, a reconstruction refused after its refinement (cycles
    // unexplained) still outranks a start that was refused outright: the
    // calibration passes can build on it, a pass on the offset alone leaves
    // the scale's distortion in it and is often refused so (loop seed 1 with
    // every effect: attempt 1 of the offset pass refined to 0.6 m of the
    // truth, refused at 2 % unexplained cycles, and the passes stopped on
    // attempt 0's refused start instead).
    const bool refined =
        std::any_of(result.state.position_active.begin(), result.state.position_active.end(),
                    [](char a) { return a != 0; });
    const int rank = converged ? (result.consistency.consistent() ? 3 : 2) : (refined ? 1 : 0);
    // Between two refused after their refinement, the one that leaves fewer
    // cycles unexplained: the next calibration pass refines it (loop seed 5
    // with every effect, the pass with the scale: attempt 3 refined the
    // previous pass to 3 cm of the truth, 2 % unexplained; attempt 2 had
    // grown a cluster 17-334 m off, 11 % unexplained, and was kept for being
    // first, and the last pass refined that).
    const bool explains_more =
        rank == 1 && chosen_rank == 1 && result.unexplained_share < chosen.unexplained_share;
    if (rank > chosen_rank || explains_more) {
      result.summary.attempts = attempt + 1;
      chosen = std::move(result);
      chosen_rank = rank;
    }
    if (rank == 3) {
      break;
    }
  }
  return chosen;
}

// A transponder with one known coordinate still has two places on its known
// line that a straight stretch of the drive cannot tell apart, and the start
// values may pick the wrong one. Held there by the known value, the solve
// bends the drive to it and the known-coordinate check would then blame the
// known values. So each such transponder is tried on its other place, the
// whole survey refined from there over every range but the multipath ones;
// where that fits decisively better (by more than the mirror test's margin)
// the survey is screened and refined again from it. Returns whether it was
// (then `chosen` is converged, also where it had been refused for its
// unexplained cycles).
bool settle_sides_of_partly_known(const Problem& problem, const Site& site,
                                  const SolveOptions& options, Attempt* chosen) {
  const double sigma = site.range_sigma_m;
  std::vector<char> base_allowed(problem.num_obs(), 1);
  for (int o = 0; o < problem.num_obs(); ++o) {
    base_allowed[o] = problem.multipath[o] != 0 ? 0 : 1;
  }
  auto refine = [&](State* state) {
    std::string solver_name;
    const internal::LmResult lm = run_refinement(problem, options, Objective::kRange, Loss::kCauchy,
                                                 base_allowed, sigma, state, &solver_name);
    return lm.termination == TerminationType::kFailure ? kNotGiven : lm.final_cost;
  };
  bool changed = false;
  State best = chosen->state;
  double best_cost = kNotGiven;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    if (problem.fixed[t][0] == problem.fixed[t][1] || best.transponder_active[t] == 0) {
      continue;
    }
    const internal::MirrorTest held =
        internal::test_mirror_image(problem, best, chosen->allowed, t, sigma * sigma);
    if (!held.tested || (held.alternative - best.transponder[t]).norm() <= site.tolerance_m) {
      continue;
    }
    if (std::isnan(best_cost)) {
      best_cost = refine(&best);
    }
    State mirrored = best;
    mirrored.transponder[t] = held.alternative;
    const double cost = refine(&mirrored);
    int ranges = 0;
    for (int o = 0; o < problem.num_obs(); ++o) {
      ranges += problem.obs[o].transponder == t && base_allowed[o] != 0 ? 1 : 0;
    }
    const double improvement = 2.0 * (best_cost - cost) / (sigma * sigma);
    if (std::isfinite(improvement) &&
        improvement > std::max(internal::kMirrorChiSquare, static_cast<double>(ranges))) {
      best = std::move(mirrored);
      best_cost = cost;
      changed = true;
    }
  }
  if (!changed) {
    return false;
  }
  // Kept only if it stays a consistent survey of all the data, as any attempt must.
  const Attempt before = *chosen;
  chosen->state = std::move(best);
  chosen->allowed = base_allowed;
  Summary& summary = chosen->summary;
  summary.ranges_rejected = reject_outliers(problem, chosen->state, sigma, options.reject_sigmas,
                                            options.threads, &chosen->allowed);
  deactivate_underdetermined(problem, chosen->allowed, options.threads, &chosen->state);
  const internal::LmResult lm =
      run_refinement(problem, options, options.objective, options.loss, chosen->allowed, sigma,
                     &chosen->state, &summary.linear_solver);
  summary.iterations += lm.iterations;
  summary.final_cost = lm.final_cost;
  summary.termination = lm.termination;
  summary.message = lm.message;
  if (summary.termination == TerminationType::kConvergence) {
    summary.unexplained_cycle_share =
        internal::count_unexplained_cycles(problem, chosen->state, sigma).share();
  }
  // One refused for its unexplained cycles must come out explaining enough of them.
  const double unexplained_limit =
      before.summary.termination == TerminationType::kConvergence
          ? std::max(before.summary.unexplained_cycle_share, internal::kMaxUnexplainedShare)
          : internal::kMaxUnexplainedShare;
  if (summary.termination != TerminationType::kConvergence ||
      summary.unexplained_cycle_share > unexplained_limit) {
    *chosen = before;
    return false;
  }
  chosen->unexplained_share = summary.unexplained_cycle_share;
  return true;
}

// Iterations of the refinement that screens each freed known coordinate.
constexpr int kKnownScreenIterations = 4;
// Iterations of the first look at a freed known coordinate. Its one
// Gauss-Newton step moved the coordinates 43-98 % of the way the converged
// refinement did (the tests' wrong and right known values, the straight
// track's the least): one it leaves within a quarter of the limit is cleared
// without the screen's further iterations, since to be beyond the limit the
// step would have had to cover less than a quarter of the way.
constexpr int kKnownFirstLookIterations = 1;

// A wrong known coordinate (a typo, a moved transponder) is held by the
// solve and absorbed: the geometry bends to it and the residual test throws
// out the ranges that disagree. Freed one at a time, each known coordinate
// is placed by the ranges alone; one that lands far from its stated value is
// named. With the frame's one redundant value the ranges cannot say which of
// the known values is wrong, only that they disagree: every coordinate that
// moved is listed, the one that moved most first.
void check_known_coordinates(const Problem& problem, const Site& site, const SolveOptions& options,
                             const State& solved) {
  const double sigma = site.range_sigma_m;
  const double limit = std::max(site.tolerance_m, 10.0 * sigma);
  std::vector<char> allowed(problem.num_obs(), 1);
  for (int o = 0; o < problem.num_obs(); ++o) {
    allowed[o] = problem.multipath[o] != 0 ? 0 : 1;
  }
  struct Moved {
    int t = 0;
    int axis = 0;
    double by = 0.0;
  };
  std::vector<Moved> moved;
  // One copy of the problem, each known coordinate freed in it in turn.
  Problem freed = problem;
  // The question is whether a coordinate moves by more than `limit`, not
  // where a converged second survey puts it: from the solution, a few steps
  // settle that (converged refinements took 9 to 35 iterations each, most of
  // the whole solve's instructions on the port), and one step clears most
  // coordinates. A coordinate the short run leaves unconverged beyond half
  // the limit is refined on to convergence from there, so a borderline move
  // is judged as before.
  SolveOptions screen_options = options;
  screen_options.max_iterations = std::min(options.max_iterations, kKnownScreenIterations);
  SolveOptions look_options = options;
  look_options.max_iterations = std::min(options.max_iterations, kKnownFirstLookIterations);
  // Every first look is run_refinement's range refinement of the solved
  // survey on the same ranges, one coordinate freed: one active set and one
  // Schur solver, made at the first look, serve them all, the coordinate
  // freed in both in turn (on the port a constructed solver was 55 ms of
  // each look's 190 ms).
  ActiveSet look_active;
  std::unique_ptr<internal::SchurSolver> look_solver;
  std::unique_ptr<internal::RangeObjective> look_objective;
  const internal::LmOptions look_lm = refinement_lm_options(look_options);
  // On `freed` as it is: every coordinate it holds held.
  auto make_look_solver = [&]() {
    look_active = ActiveSet::from_state(freed, solved, allowed, /*fix_known=*/true);
    look_solver =
        std::make_unique<internal::SchurSolver>(freed, look_active, look_options.linear_solver,
                                                look_options.dense_limit, look_options.threads);
    look_objective = std::make_unique<internal::RangeObjective>(
        freed, internal::RobustLoss{Loss::kCauchy, look_options.loss_scale_sigmas * sigma},
        look_solver->workers());
  };
  auto set_look_free = [&](int t, int axis) {
    if (look_solver == nullptr) {
      make_look_solver();
      return;
    }
    look_active.transponder_free[2 * t + axis] =
        solved.transponder_active[t] != 0 && !freed.held(t, axis) ? 1 : 0;
    look_solver->free_coordinates_changed();
  };
  // The first looks at the exactly known coordinates are one step each from
  // the same linearisation of the solved survey, each freeing one
  // coordinate of the same held system: all of them come from one
  // factorisation (SchurSolver::steps_freeing_each), each taken where it
  // lowers the cost as the look's LM iteration would take it. A prior's look
  // also drops its residual, and a step the cost refuses is left to that LM
  // iteration, which damps it further (on the port the four looks were four
  // factorisations of the whole drive, 0.45 s).
  std::vector<double> first_look(2 * static_cast<std::size_t>(problem.num_transponders()),
                                 std::numeric_limits<double>::quiet_NaN());
  std::vector<int> exactly_known;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    for (int axis = 0; axis < 2; ++axis) {
      if (problem.held(t, axis) && solved.transponder_active[t] != 0) {
        exactly_known.push_back(2 * t + axis);
      }
    }
  }
  if (!exactly_known.empty()) {
    make_look_solver();
    internal::BlockSystem system;
    look_objective->linearize(solved, look_active, &system);
    const double cost = look_objective->cost(solved, look_active);
    std::vector<std::vector<Vec2>> dT;
    std::vector<std::vector<Vec2>> dB;
    if (std::isfinite(cost) &&
        look_solver->steps_freeing_each(system, look_lm.initial_lambda, exactly_known, &dT, &dB)) {
      State candidate = solved;
      for (std::size_t q = 0; q < exactly_known.size(); ++q) {
        for (int t = 0; t < problem.num_transponders(); ++t) {
          candidate.transponder[t] = solved.transponder[t] + dT[q][t];
        }
        for (int k = 0; k < problem.num_cycles(); ++k) {
          candidate.position[k] = solved.position[k] + dB[q][k];
        }
        // The exactly known coordinate has no residual of its own: the cost
        // with it freed is the held set's.
        const double new_cost = look_objective->cost(candidate, look_active);
        const int t = exactly_known[q] / 2;
        const int axis = exactly_known[q] % 2;
        if (std::isfinite(new_cost) && new_cost < cost && candidate.transponder[t].allFinite()) {
          first_look[exactly_known[q]] = candidate.transponder[t](axis);
        }
      }
    }
  }
  for (int t = 0; t < problem.num_transponders(); ++t) {
    for (int axis = 0; axis < 2; ++axis) {
      if (!problem.fixed[t][axis] || solved.transponder_active[t] == 0) {
        continue;
      }
      // A prior is freed with its residual: the ranges alone place the coordinate.
      freed.fixed[t][axis] = false;
      freed.prior_weight[t][axis] = 0.0;
      std::string solver_name;
      State state = solved;
      const double looked = first_look[2 * static_cast<std::size_t>(t) + axis];
      const bool stepped_together = std::isfinite(looked);
      bool cleared = false;
      internal::LmResult lm;
      if (stepped_together) {
        cleared = std::abs(looked - problem.known[t](axis)) <= 0.25 * limit;
      } else {
        set_look_free(t, axis);
        lm = internal::levenberg_marquardt(freed, look_active, *look_objective, *look_solver,
                                           look_lm, &state);
        cleared = lm.termination != TerminationType::kFailure && state.transponder[t].allFinite() &&
                  std::abs(state.transponder[t](axis) - problem.known[t](axis)) <= 0.25 * limit;
      }
      if (!cleared) {
        state = solved;
        lm = run_refinement(freed, screen_options, Objective::kRange, Loss::kCauchy, allowed, sigma,
                            &state, &solver_name);
        if (lm.termination == TerminationType::kNoConvergence && state.transponder[t].allFinite() &&
            std::abs(state.transponder[t](axis) - problem.known[t](axis)) > 0.5 * limit) {
          lm = run_refinement(freed, options, Objective::kRange, Loss::kCauchy, allowed, sigma,
                              &state, &solver_name);
        }
      }
      freed.fixed[t][axis] = true;
      freed.prior_weight[t][axis] = problem.prior_weight[t][axis];
      if (!stepped_together) {
        set_look_free(t, axis);
      }
      if (cleared || lm.termination == TerminationType::kFailure ||
          !state.transponder[t].allFinite()) {
        continue;
      }
      const double by = state.transponder[t](axis) - problem.known[t](axis);
      if (std::abs(by) > limit) {
        moved.push_back({t, axis, by});
      }
    }
  }
  if (moved.empty()) {
    return;
  }
  std::sort(moved.begin(), moved.end(),
            [](const Moved& a, const Moved& b) { return std::abs(a.by) > std::abs(b.by); });
  const Moved& worst = moved.front();
  const int id = problem.transponder_ids[worst.t];
  const TransponderSpec* spec = site.find(id);
  const char* axis_name = worst.axis == 0 ? "x" : "y";
  const bool prior = problem.has_prior(worst.t, worst.axis);
  const TransponderPrior* prior_row = nullptr;
  for (const TransponderPrior& p : site.priors) {
    prior_row = (prior && p.id == id) ? &p : prior_row;
  }
  char detail[320];
  std::snprintf(detail, sizeof detail,
                "transponder %d: the ranges put %s at %.3f m, %.3f m from the %s %.3f m (limit "
                "%.3f m): a wrong or moved %s",
                id, axis_name, problem.known[worst.t](worst.axis) + worst.by, worst.by,
                prior ? "prior" : "known", problem.known[worst.t](worst.axis), limit,
                prior ? "transponder since the earlier survey" : "known coordinate");
  std::string message = detail;
  if (moved.size() > 1) {
    message += "; the ranges also disagree with";
    for (std::size_t i = 1; i < moved.size(); ++i) {
      std::snprintf(detail, sizeof detail, "%s %s of transponder %d (%.3f m)", i > 1 ? "," : "",
                    moved[i].axis == 0 ? "x" : "y", problem.transponder_ids[moved[i].t],
                    moved[i].by);
      message += detail;
    }
    message += " (one of them is wrong; check each)";
  }
  if (prior_row != nullptr) {
    throw InputError(prior_row->source.empty() ? "prior" : prior_row->source,
                     prior_row->source_line, std::string(axis_name) + "_m", message);
  }
  throw InputError(site.source.empty() ? "site" : site.source,
                   spec != nullptr ? spec->source_line : 0,
                   std::string("transponder.") + axis_name + "_m", message);
}

// With the range scale estimated, the known values fix the frame and the
// scale together. Where one of them is needed to fix the scale, the ranges
// cannot check it: a wrong value scales the whole survey, every range still
// fits, and the known-coordinate check (calibration held) sees nothing. Seed
// site seed 5 with every effect and transponder 18's known y 1 m low
// converged so with the scale at 0.9804 and 14 transponders `ok` up to 5.3 m
// off (found on branch 9b). Every simulated site with a scale is like that
// (four known values: the frame and the scale, nothing to spare), so this is
// said, not refused: the survey is right where the known values are. Returns
// the note naming the first known value the ranges, with it freed and the
// calibration estimated, place worse than a third of the known-coordinate
// check's limit; "" where every one would be checked.
std::string unchecked_known_coordinates(const Problem& raw, const Site& site,
                                        const std::vector<char>& allowed, const State& state,
                                        const internal::RangeCalibration& calibration) {
  const double limit = std::max(site.tolerance_m, 10.0 * site.range_sigma_m);
  const std::vector<std::array<double, 2>> sigmas =
      internal::freed_known_coordinate_sigmas(raw, site, allowed, state, calibration);
  for (int t = 0; t < raw.num_transponders(); ++t) {
    for (int axis = 0; axis < 2; ++axis) {
      const double sigma = sigmas[t][axis];
      if (std::isnan(sigma) || sigma <= limit / 3.0) {
        continue;
      }
      char placed[80];
      if (std::isfinite(sigma)) {
        std::snprintf(placed, sizeof placed, "to +-%.3f m only", sigma);
      } else {
        std::snprintf(placed, sizeof placed, "not at all");
      }
      char note[320];
      std::snprintf(note, sizeof note,
                    "known coordinates not checked: the range scale needs the known %s of "
                    "transponder %d (freed, the ranges place it %s), so a wrong known value "
                    "would scale the survey unseen; one more known coordinate lets the ranges "
                    "check them",
                    axis == 0 ? "x" : "y", raw.transponder_ids[t], placed);
      return note;
    }
  }
  return "";
}

bool has_state(const Problem& problem, const Attempt& attempt) {
  return attempt.state.position_active.size() == problem.cycle_ids.size() &&
         std::any_of(attempt.state.position_active.begin(), attempt.state.position_active.end(),
                     [](char a) { return a != 0; });
}

std::string describe(const std::vector<RangeCalibrationResult>& results) {
  std::string text;
  char buffer[160];
  for (const RangeCalibrationResult& r : results) {
    if (r.unit == "m") {
      std::snprintf(buffer, sizeof buffer, "%s %+.4f +- %.4f m (%s)", r.name.c_str(), r.value,
                    r.sigma, r.scope.c_str());
    } else {
      std::snprintf(buffer, sizeof buffer, "%s %.6f +- %.6f (%s)", r.name.c_str(), r.value, r.sigma,
                    r.scope.c_str());
    }
    text += (text.empty() ? "" : ", ") + std::string(buffer);
  }
  return text;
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
    if (drive.parts.size() > 1) {
      // One continuous path would join the drives across the gap between them.
      throw InputError(drive.source.empty() ? "drive" : drive.source, 0, "",
                       "several drives are solved per cycle; a continuous-time solve (no cycle "
                       "column, or odometry given) takes one drive");
    }
    return internal::solve_continuous(drive, site, odometry, options, progress);
  }
  return internal::solve_per_cycle(drive, site, options, progress, true);
}

namespace internal {

Survey solve_per_cycle(const Drive& drive, const Site& site, const SolveOptions& options,
                       const ProgressCallback& progress, bool test_residual_structure) {
  const auto started = std::chrono::steady_clock::now();
  // Before any geometry: multipath far above each transponder's range series,
  // and ranges polled during a cycle moved along it to the cycle's instant.
  internal::RangeSeriesOptions series_options;
  series_options.range_sigma_m = site.range_sigma_m;
  series_options.threads = options.threads;
  const internal::RangeSeries series = internal::filter_range_series(drive, series_options);
  Drive aligned = drive;
  for (std::size_t i = 0; i < aligned.ranges.size(); ++i) {
    aligned.ranges[i].range_m = series.aligned_range_m[i];
  }
  Problem raw = internal::build_problem(aligned, site);
  for (int o = 0; o < raw.num_obs(); ++o) {
    raw.multipath[o] = series.multipath[static_cast<std::size_t>(raw.obs[o].drive_index)];
  }

  double start_seconds = 0.0;
  Problem problem = raw;
  const bool calibrate = site.range_offset != RangeOffsetModel::kNone || site.range_scale;
  const bool second_pass = calibrate || series.polled_within_cycle;
  Attempt chosen = run_attempts(problem, site, options, progress, "",
                                test_residual_structure && !second_pass, &start_seconds);

  // A second pass on better ranges: those polled during a cycle moved to its
  // instant along the reconstructed drive (the series curve is coarse where a
  // transponder answers rarely), the range offset and scale estimated jointly
  // with the geometry and taken out. The pipeline runs again on the corrected
  // ranges (its residual test and consistency check then see true ranges),
  // and the calibration is refined jointly once more from its result.
  std::vector<RangeCalibrationResult> calibration_results;
  std::vector<Mat2> joint_covariance;
  // The known values the scale needs, where the ranges cannot check them.
  std::string unchecked_note;
  if (second_pass && has_state(problem, chosen)) {
    const internal::RobustLoss loss{options.loss, options.loss_scale_sigmas * site.range_sigma_m};
    Problem measured = internal::build_problem(drive, site);
    measured.multipath = raw.multipath;
    const Problem aligned_problem = raw;
    internal::RangeCalibration calibration = internal::RangeCalibration::identity(raw);
    internal::RangeCalibrationEstimate estimate;
    auto refuse_if_unobservable = [&]() {
      if (!estimate.message.empty()) {
        throw InputError(site.source.empty() ? "site" : site.source, 0, estimate.field,
                         estimate.message);
      }
    };
    // A first reconstruction on ranges 0.2 m long may itself be off, and so
    // its calibration: passes repeat until the calibration settles.
    constexpr int kMaxPasses = 4;
    // The scale joins once the offset alone has settled (within 2 cm of the
    // previous pass), not on the second pass whatever the offset did: from a
    // reconstruction still distorted by the offset the joint estimate leads
    // the passes to a worse reconstruction (seed 4 with every effect: 2 % of
    // its cycles unexplained, refused; joined late it converges). One pass
    // more than before, for the pass on the offset alone.
    bool scale_joined = !site.range_scale || site.range_offset == RangeOffsetModel::kNone;
    for (int pass = 0; pass < kMaxPasses; ++pass) {
      // Only a refined reconstruction knows the drive well enough to move
      // ranges along it; before that the series curve's alignment stands. One
      // refused only for the cycles it leaves unexplained counts: the polling
      // left in the ranges can be what leaves them so (seed site seed 2 with
      // every effect: every located transponder within 6.4 cm of the truth,
      // no pass converged and the ranges were never moved; with the missing
      // cycles placed but the ranges not moved still refused, 2 % unexplained).
      if (series.polled_within_cycle &&
          (chosen.summary.termination == TerminationType::kConvergence ||
           std::isfinite(chosen.unexplained_share))) {
        raw = internal::motion_corrected_problem(measured, aligned_problem, drive, chosen.state);
      }
      const internal::RangeCalibration before = calibration;
      if (calibrate) {
        // From a first reconstruction on uncorrected ranges the scale, weakly
        // observed on a small site (a similarity of the geometry nearly
        // absorbs it), can land in a wrong minimum: the offset, the larger
        // error, is taken out first and the scale joins when it has settled.
        Site first_site = site;
        if (!scale_joined && site.range_offset != RangeOffsetModel::kNone) {
          first_site.range_scale = false;
        }
        internal::State first = chosen.state;
        // Over every range but the multipath ones, with the robust loss, not
        // over the ranges the residual test kept: on miscalibrated ranges it
        // kept those that fit the reconstruction, and they pull the
        // calibration toward it (seed 5: from the true geometry and
        // calibration, on the ranges its solve kept, the joint estimate
        // slides from scale 1.002 to 0.994; on all of them it stays).
        std::vector<char> unfiltered(raw.num_obs(), 1);
        for (int o = 0; o < raw.num_obs(); ++o) {
          unfiltered[o] = raw.multipath[o] != 0 ? 0 : 1;
        }
        estimate = internal::estimate_range_calibration(raw, first_site, unfiltered, loss, &first,
                                                        &calibration);
        refuse_if_unobservable();
      }
      double change = std::abs(calibration.scale - before.scale) * 100.0;
      for (std::size_t t = 0; t < calibration.offset_m.size(); ++t) {
        change = std::max(change, std::abs(calibration.offset_m[t] - before.offset_m[t]));
      }
      const bool all_estimated = scale_joined;
      if (!scale_joined && pass > 0 && change < 0.02) {
        scale_joined = true;
      }
      const bool settled = all_estimated && pass > 0 && change < 0.01 &&
                           chosen.summary.termination == TerminationType::kConvergence;
      const bool moved =
          series.polled_within_cycle && chosen.summary.termination == TerminationType::kConvergence;
      if ((settled || !calibrate) && !moved) {
        break;  // nothing new to run the pipeline on
      }
      problem = internal::corrected_problem(raw, calibration);
      // Ranges with the scale still in them leave structured residuals in a
      // right geometry too (as on the first pass): the structure is tested
      // once the scale has been estimated, not on a pass on the offset
      // alone, whose attempts it would all refuse (hall 5: six pipeline runs
      // instead of two).
      // The previous pass's reconstruction is refined once more after the
      // blind starts where it converged, and also where its refinement was
      // refused only for the cycles it leaves unexplained: on ranges still
      // carrying the offset that can be the offset's doing (loop seed 5 with
      // every effect: the first pass's one start that fit the known
      // coordinates refined to 5 % unexplained, two transponders 19-24 m off;
      // all three blind starts of the offset pass misfit the known
      // coordinates, 1.6-4.1 m, or lost a known transponder; refined from the
      // first pass on the corrected ranges every transponder came within
      // 0.8 m). Every test after the start applies to it as to the others.
      const bool converged = chosen.summary.termination == TerminationType::kConvergence;
      const bool refined = std::isfinite(chosen.unexplained_share);
      Attempt again = run_attempts(problem, site, options, progress,
                                   "second pass: ", test_residual_structure && all_estimated,
                                   &start_seconds, converged || refined ? &chosen.state : nullptr);
      if (!has_state(problem, again)) {
        chosen = std::move(again);
        break;
      }
      chosen = std::move(again);
      if (settled || (!calibrate && pass == 0)) {
        break;
      }
    }
    if (calibrate && has_state(problem, chosen)) {
      estimate = internal::estimate_range_calibration(raw, site, chosen.allowed, loss,
                                                      &chosen.state, &calibration);
      refuse_if_unobservable();
      if (site.range_scale) {
        unchecked_note =
            unchecked_known_coordinates(raw, site, chosen.allowed, chosen.state, calibration);
      }
      problem = internal::corrected_problem(raw, calibration);
    }
    if (calibrate) {
      calibration_results = estimate.results;
      joint_covariance = estimate.transponder_covariance;
    }
  }

  bool refused_for_unexplained_cycles =
      chosen.summary.termination != TerminationType::kConvergence &&
      std::isfinite(chosen.unexplained_share);
  // A partly known transponder on the wrong one of its two places leaves the
  // cycles near it unexplained, so the side is settled on a reconstruction
  // refused for that too (straight seed 4: transponder 6, y known, 17 m off
  // on its known line; 1.6 % of the cycles unexplained, refused; on its other
  // place 1.0 %, converged, every test after it passed).
  if (chosen.summary.termination == TerminationType::kConvergence ||
      (refused_for_unexplained_cycles && has_state(problem, chosen))) {
    if (settle_sides_of_partly_known(problem, site, options, &chosen)) {
      refused_for_unexplained_cycles = false;
      chosen.consistency_tested = false;  // a new state: its residuals are tested below
    }
  } else if (has_priors(problem) && has_state(problem, chosen) &&
             chosen.summary.unexplained_cycle_share > 0.0) {
    // A prior held wrong by its tight sigma (a transponder moved since the
    // earlier survey) can bend a refined reconstruction until cycles fit no
    // position, and it is refused for that (a tenth of hall seed 3 with an
    // offset to estimate and one prior 1 m off: 2 % of the cycles). The
    // survey is refused either way; the prior the ranges contradict is the
    // reason to name.
    check_known_coordinates(problem, site, options, chosen.state);
  }
  if (chosen.summary.termination == TerminationType::kConvergence) {
    check_known_coordinates(problem, site, options, chosen.state);
    // Once more on what is reported if the joint calibration above moved it.
    if (test_residual_structure && (calibrate || !chosen.consistency_tested)) {
      chosen.consistency = residual_consistency(problem, site, chosen.state, chosen.allowed);
    }
    if (!chosen.consistency.consistent()) {
      chosen.summary.termination = TerminationType::kNoConvergence;
      chosen.summary.message = chosen.consistency.reason;
    }
  }
  // A survey refused for the cycles it leaves unexplained says which
  // transponder it bends around where the residuals' structure tells (on
  // ranges the structure test trusts): the refusal then points at what to
  // check on site. Seed site seed 5 with every effect: transponder 18 (y
  // known) has two adjacent reflection bursts over its whole closest pass, 80
  // of its 191 ranges 0.6-0.94 m long; the known y against those ranges
  // bends the geometry and the scale lands at 0.995 (true 1.002); named at
  // 7.1 standard errors. A note on a refusal, never a reason to accept.
  if (test_residual_structure && (calibrate || !second_pass) && refused_for_unexplained_cycles &&
      has_state(problem, chosen)) {
    const internal::ConsistencyReport bent =
        residual_consistency(problem, site, chosen.state, chosen.allowed);
    if (!bent.consistent()) {
      chosen.summary.message += "; " + bent.reason;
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
  internal::fill_results(problem, site, chosen.state, chosen.allowed, options, &survey,
                         joint_covariance.empty() ? nullptr : &joint_covariance);
  if (summary.termination == TerminationType::kConvergence) {
    // A straight stretch leaves a transponder's side open: never reported as surveyed.
    // A mirror image the drive decides is far worse within a few iterations;
    // one it does not converges as fast as the solve did. More would cost
    // time on every curved site for no change of status.
    SolveOptions mirror_options = options;
    mirror_options.max_iterations = std::min(options.max_iterations, 15);
    const internal::JointRefinement refine_jointly = [&](State* state) {
      std::string solver_name;
      const internal::LmResult lm =
          run_refinement(problem, mirror_options, lprcal::Objective::kRange, lprcal::Loss::kCauchy,
                         chosen.allowed, site.range_sigma_m, state, &solver_name);
      return lm.termination == TerminationType::kFailure ? kNotGiven : lm.final_cost;
    };
    internal::classify_degenerate_geometry(problem, site, chosen.state, chosen.allowed,
                                           refine_jointly, &survey, options.threads);
    // Ranges from two places (a transponder moved, or ids swapped halfway):
    // its rejected ranges agree on a second place of their own.
    const std::vector<internal::TransponderRanges> ranges =
        internal::ranges_by_transponder(problem, chosen.state, chosen.allowed);
    const double limit = options.reject_sigmas * site.range_sigma_m;
    std::vector<char> fully_known(problem.num_transponders(), 0);
    for (int t = 0; t < problem.num_transponders(); ++t) {
      fully_known[t] = problem.held(t, 0) && problem.held(t, 1) ? 1 : 0;
    }
    internal::check_known_at_one_place(ranges, chosen.state.transponder, fully_known,
                                       problem.transponder_ids, site, limit);
    internal::mark_conflicting(internal::find_second_places(ranges, chosen.state.transponder, site,
                                                            limit, survey, options.threads),
                               &survey);
  }
  if (!calibration_results.empty()) {
    // Stated at the range sigma; scaled up as the transponders' when the residuals say worse.
    const double inflation = std::sqrt(std::max(1.0, summary.variance_factor));
    for (RangeCalibrationResult& r : calibration_results) {
      r.sigma *= inflation;
    }
    survey.range_calibration = calibration_results;
    summary.calibration = describe(calibration_results);
    if (!unchecked_note.empty()) {
      summary.calibration += "; " + unchecked_note;
    }
  }
  internal::fill_range_results(problem, drive, chosen.state, chosen.allowed, &survey);
  // Every pass of the residual test counted only what it removed itself; the
  // summary counts every range rejected in the end, as the table's rows do.
  summary.ranges_rejected = 0;
  summary.ranges_multipath = 0;
  for (const RangeResult& range : survey.ranges) {
    summary.ranges_rejected += range.use == RangeUse::kOutlier ||
                                       range.use == RangeUse::kUnitError ||
                                       range.use == RangeUse::kMultipath
                                   ? 1
                                   : 0;
    summary.ranges_multipath += range.use == RangeUse::kMultipath ? 1 : 0;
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

}  // namespace internal

}  // namespace lprcal
