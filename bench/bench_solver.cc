// Google Benchmark cases of the survey solver (docs/performance.md):
//   BM_Solve/<kind>/<seed>                 the whole solve() from no start values, all cores
//   BM_RefineFromTruth/<kind>              Levenberg-Marquardt alone, from the perturbed truth
//   BM_SchurStep/<kind>/<solver>           one linearisation and Schur solve at the truth
//   BM_CompareCeres/<kind>/<seed>          lprcal and Ceres from the same start, one run
//                                          (compiled only when Ceres is found)
// and, for hall and loop, BM_Solve/<kind>/<seed>/solver_threads:1 and
// BM_RefineFromTruth/<kind>/solver_threads:1. `--large` adds the port cases, among them
// BM_Solve/port/1/cycles:<n>, the port's route driven in n cycles. `--huge` adds
// BM_Solve/terminal/1 (10^6 cycles, about 2000 transponders) and its route in fewer cycles.
// Simulations and problem set-up happen outside the timed loops.

#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <map>
#include <memory>
#include <random>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "block_system.h"
#include "levenberg_marquardt.h"
#include "lprcal/memory.h"
#include "lprcal/simulate.h"
#include "lprcal/solve.h"
#include "lprcal/survey.h"
#include "objectives.h"
#include "problem.h"
#include "support/test_support.h"
#ifdef LPRCAL_BENCH_HAVE_CERES
#include "ceres_refine.h"
#endif

namespace lprcal {
namespace {

using internal::ActiveSet;
using internal::BlockSystem;
using internal::Problem;
using internal::State;
using internal::Vec2;

// The Cauchy scale of the default solve: 3 sigma of the simulated 3 cm range noise.
constexpr double kCauchyScaleM = 0.09;
// Perturbation of the oracle start, 1 sigma per coordinate, and its fixed seed.
constexpr double kPerturbationM = 0.2;
constexpr std::uint64_t kPerturbationSeed = 20240601;

// Peak resident set size of the process so far (ru_maxrss is in KiB on Linux).
double peak_rss_mb() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_maxrss) / 1024.0;
}

// CPU time of the whole process so far, every thread, user and system.
double process_cpu_seconds() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  auto seconds = [](const timeval& t) {
    return static_cast<double>(t.tv_sec) + 1e-6 * static_cast<double>(t.tv_usec);
  };
  return seconds(usage.ru_utime) + seconds(usage.ru_stime);
}

// Simulations are cached: Google Benchmark calls a case several times while
// it settles on an iteration count, and the simulation is not what is timed.
// `cycles` > 0 drives the kind's route in that many cycles (SimulationOptions::cycles).
const Simulation& simulation_of(SiteKind kind, std::uint64_t seed, int cycles = 0) {
  static std::map<std::tuple<int, std::uint64_t, int>, std::unique_ptr<Simulation>> cache;
  auto& entry = cache[{static_cast<int>(kind), seed, cycles}];
  if (!entry) {
    SimulationOptions options;
    options.kind = kind;
    options.seed = seed;
    options.cycles = cycles;
    entry = std::make_unique<Simulation>(simulate(options));
  }
  return *entry;
}

struct Errors {
  double rms_m = std::nan("");
  double max_m = std::nan("");
  int compared = 0;
};

// Errors of the located transponders that are not fully known, against the truth.
Errors survey_errors(const Survey& survey, const Simulation& simulation) {
  std::map<long long, Vec2> truth;
  for (const TruePosition& t : simulation.truth) {
    truth[t.key] = Vec2(t.x_m, t.y_m);
  }
  Errors errors;
  double sum = 0.0;
  double max = 0.0;
  for (const TransponderResult& row : survey.transponders) {
    if (row.status == TransponderStatus::kKnown || !std::isfinite(row.x_m) ||
        truth.count(row.id) == 0) {
      continue;
    }
    const double e = (Vec2(row.x_m, row.y_m) - truth.at(row.id)).norm();
    sum += e * e;
    max = std::max(max, e);
    ++errors.compared;
  }
  if (errors.compared > 0) {
    errors.rms_m = std::sqrt(sum / errors.compared);
    errors.max_m = max;
  }
  return errors;
}

// The solver's view of a simulation with the true geometry as its state.
struct Oracle {
  Problem problem;
  State truth;
};

Oracle make_oracle(const Simulation& simulation) {
  Oracle oracle;
  oracle.problem = internal::build_problem(simulation.drive, simulation.site);
  const Problem& problem = oracle.problem;
  oracle.truth = testing::true_state(problem, simulation);
  for (int k = 0; k < problem.num_cycles(); ++k) {
    // Fewer than three ranges leave a position (nearly) undetermined.
    oracle.truth.position_active[k] = problem.cycle_begin[k + 1] - problem.cycle_begin[k] >= 3;
  }
  return oracle;
}

// Normal numbers from std::mt19937_64 by Marsaglia's polar method, made here
// because std::normal_distribution differs between standard libraries: the
// oracle start is the same wherever the benchmark is built.
class Gaussian {
 public:
  explicit Gaussian(std::uint64_t seed) : rng_(seed) {}
  double operator()(double sigma) {
    if (has_spare_) {
      has_spare_ = false;
      return sigma * spare_;
    }
    double u = 0.0;
    double v = 0.0;
    double s = 0.0;
    do {
      u = 2.0 * uniform() - 1.0;
      v = 2.0 * uniform() - 1.0;
      s = u * u + v * v;
    } while (s >= 1.0 || s == 0.0);
    const double factor = std::sqrt(-2.0 * std::log(s) / s);
    spare_ = v * factor;
    has_spare_ = true;
    return sigma * u * factor;
  }

 private:
  double uniform() { return static_cast<double>(rng_() >> 11) * 0x1.0p-53; }

  std::mt19937_64 rng_;
  double spare_ = 0.0;
  bool has_spare_ = false;
};

// The truth with Gaussian noise on every free transponder coordinate and every position.
State perturbed(const Problem& problem, const State& truth) {
  Gaussian noise(kPerturbationSeed);
  State state = truth;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    for (int c = 0; c < 2; ++c) {
      const double delta = noise(kPerturbationM);
      if (!problem.fixed[t][c]) {
        state.transponder[t](c) += delta;
      }
    }
  }
  for (Vec2& b : state.position) {
    b.x() += noise(kPerturbationM);
    b.y() += noise(kPerturbationM);
  }
  return state;
}

double transponder_rms_error(const Problem& problem, const State& state, const State& truth) {
  double sum = 0.0;
  int count = 0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    if (!problem.fully_known(t)) {
      sum += (state.transponder[t] - truth.transponder[t]).squaredNorm();
      ++count;
    }
  }
  return count > 0 ? std::sqrt(sum / count) : 0.0;
}

void BM_Solve(benchmark::State& state, SiteKind kind, std::uint64_t seed, int threads, int cycles) {
  const Simulation& simulation = simulation_of(kind, seed, cycles);
  SolveOptions options;
  options.threads = threads;
  Survey survey;
  double start_seconds = 0.0;
  double refine_seconds = 0.0;
  // Google Benchmark's CPU time is the main thread's; the Schur steps also run on the pool.
  const double cpu_before = process_cpu_seconds();
  for (auto _ : state) {
    survey = solve(simulation.drive, simulation.site, options);
    benchmark::DoNotOptimize(survey.transponders.data());
    start_seconds += survey.summary.start_seconds;
    refine_seconds += survey.summary.refine_seconds;
  }
  const double process_cpu_s = process_cpu_seconds() - cpu_before;
  const Errors errors = survey_errors(survey, simulation);
  const Summary& summary = survey.summary;
  state.counters["start_s"] = benchmark::Counter(start_seconds, benchmark::Counter::kAvgIterations);
  state.counters["refine_s"] =
      benchmark::Counter(refine_seconds, benchmark::Counter::kAvgIterations);
  state.counters["process_cpu_s"] =
      benchmark::Counter(process_cpu_s, benchmark::Counter::kAvgIterations);
  state.counters["lm_iterations"] = summary.iterations;
  state.counters["transponders"] = static_cast<double>(simulation.truth.size());
  state.counters["transponders_ok"] = summary.transponders_ok;
  state.counters["transponders_known"] = summary.transponders_known;
  state.counters["transponders_poor"] = summary.transponders_poor;
  state.counters["transponders_unobservable"] = summary.transponders_unobservable;
  state.counters["transponders_ambiguous"] = summary.transponders_ambiguous;
  state.counters["cycles"] = summary.cycles_total;
  state.counters["observations"] = static_cast<double>(simulation.drive.ranges.size());
  state.counters["rms_error_m"] = errors.rms_m;
  state.counters["max_error_m"] = errors.max_m;
  state.counters["converged"] = summary.termination == TerminationType::kConvergence ? 1.0 : 0.0;
  state.counters["peak_rss_mb"] = peak_rss_mb();
  state.SetLabel(std::string(to_string(summary.termination)) + ", " + summary.linear_solver +
                 (summary.usable() ? "" : ": " + summary.message));
}

void BM_RefineFromTruth(benchmark::State& state, SiteKind kind, int threads) {
  const Simulation& simulation = simulation_of(kind, 1);
  const Oracle oracle = make_oracle(simulation);
  const Problem& problem = oracle.problem;
  const State start = perturbed(problem, oracle.truth);
  const ActiveSet active = ActiveSet::from_state(problem, start, {}, /*fix_known=*/true);
  // The tolerances of the solve's final refinement.
  const SolveOptions solve_options;
  internal::LmOptions lm;
  lm.max_iterations = solve_options.max_iterations;
  lm.function_tolerance = solve_options.function_tolerance;
  lm.parameter_tolerance = solve_options.parameter_tolerance;
  State refined;
  internal::LmResult result;
  std::string solver_name;
  long long total_lm_iterations = 0;
  double lm_seconds = 0.0;
  for (auto _ : state) {
    refined = start;
    const auto begin = std::chrono::steady_clock::now();
    internal::SchurSolver solver(problem, active, solve_options.linear_solver,
                                 solve_options.dense_limit, threads);
    const internal::RangeObjective objective(
        problem, internal::RobustLoss{Loss::kCauchy, kCauchyScaleM}, solver.workers());
    result = internal::levenberg_marquardt(problem, active, objective, solver, lm, &refined);
    lm_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - begin).count();
    total_lm_iterations += result.iterations;
    solver_name = solver.linear_solver_name();
  }
  state.counters["cycles"] = problem.num_cycles();
  state.counters["transponders"] = problem.num_transponders();
  state.counters["observations"] = problem.num_obs();
  state.counters["lm_iterations"] = result.iterations;
  state.counters["per_iteration_s"] =
      total_lm_iterations > 0 ? lm_seconds / static_cast<double>(total_lm_iterations) : 0.0;
  state.counters["start_rms_error_m"] = transponder_rms_error(problem, start, oracle.truth);
  state.counters["rms_error_m"] = transponder_rms_error(problem, refined, oracle.truth);
  state.counters["converged"] = result.termination == TerminationType::kConvergence ? 1.0 : 0.0;
  state.counters["peak_rss_mb"] = peak_rss_mb();
  state.SetLabel(std::string(to_string(result.termination)) + ", " + solver_name + ": " +
                 result.message);
}

void BM_SchurStep(benchmark::State& state, SiteKind kind, LinearSolverType type) {
  const Simulation& simulation = simulation_of(kind, 1);
  const Oracle oracle = make_oracle(simulation);
  const Problem& problem = oracle.problem;
  const ActiveSet active = ActiveSet::from_state(problem, oracle.truth, {}, /*fix_known=*/true);
  const SolveOptions solve_options;
  // Symbolic analysis happens once per refinement, not per step: outside the loop.
  internal::SchurSolver solver(problem, active, type, solve_options.dense_limit,
                               solve_options.threads);
  const internal::RangeObjective objective(
      problem, internal::RobustLoss{Loss::kCauchy, kCauchyScaleM}, solver.workers());
  BlockSystem system;
  std::vector<Vec2> dT;
  std::vector<Vec2> dB;
  // The LM's initial damping.
  const double lambda = internal::LmOptions{}.initial_lambda;
  bool ok = true;
  for (auto _ : state) {
    objective.linearize(oracle.truth, active, &system);
    ok = solver.solve(system, lambda, &dT, &dB) && ok;
    benchmark::DoNotOptimize(dT.data());
    benchmark::DoNotOptimize(dB.data());
  }
  if (!ok) {
    state.SkipWithError("the reduced system is not positive definite");
  }
  state.counters["free_coordinates"] = static_cast<double>(
      std::count(active.transponder_free.begin(), active.transponder_free.end(), 1));
  state.counters["cycles"] = problem.num_cycles();
  state.counters["observations"] = problem.num_obs();
  state.counters["peak_rss_mb"] = peak_rss_mb();
  state.SetLabel(solver.linear_solver_name());
}

#ifdef LPRCAL_BENCH_HAVE_CERES
// lprcal against Ceres Solver in one run, interleaved so that the load of the
// machine weighs on both alike: per iteration lprcal's whole solve from no
// start values, lprcal's refinement from the oracle start and Ceres'
// refinement from the same start (same residuals, loss and fixed coordinates).
void BM_CompareCeres(benchmark::State& state, SiteKind kind, std::uint64_t seed, int threads,
                     bool ceres_sparse, bool with_solve) {
  const Simulation& simulation = simulation_of(kind, seed);
  const Oracle oracle = make_oracle(simulation);
  const Problem& problem = oracle.problem;
  const State start = perturbed(problem, oracle.truth);
  const ActiveSet active = ActiveSet::from_state(problem, start, {}, /*fix_known=*/true);
  SolveOptions solve_options;
  solve_options.threads = threads;
  internal::LmOptions lm;
  lm.max_iterations = solve_options.max_iterations;
  lm.function_tolerance = solve_options.function_tolerance;
  lm.parameter_tolerance = solve_options.parameter_tolerance;
  double total_s = 0.0;
  double refine_s = 0.0;
  double ceres_s = 0.0;
  double ceres_build_s = 0.0;
  Survey survey;
  State lprcal_refined;
  State ceres_refined;
  internal::LmResult lm_result;
  bench::CeresRefineResult ceres_result;
  for (auto _ : state) {
    auto begin = std::chrono::steady_clock::now();
    if (with_solve) {
      survey = solve(simulation.drive, simulation.site, solve_options);
    }
    total_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - begin).count();

    lprcal_refined = start;
    begin = std::chrono::steady_clock::now();
    internal::SchurSolver solver(problem, active, solve_options.linear_solver,
                                 solve_options.dense_limit, threads);
    const internal::RangeObjective objective(
        problem, internal::RobustLoss{Loss::kCauchy, kCauchyScaleM}, solver.workers());
    lm_result =
        internal::levenberg_marquardt(problem, active, objective, solver, lm, &lprcal_refined);
    refine_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - begin).count();

    ceres_refined = start;
    ceres_result =
        bench::ceres_refine(problem, active, kCauchyScaleM, ceres_sparse, &ceres_refined);
    ceres_s += ceres_result.solve_seconds;
    ceres_build_s += ceres_result.build_seconds;
  }
  const double runs = static_cast<double>(state.iterations());
  const Errors errors = survey_errors(survey, simulation);
  if (with_solve) {
    state.counters["lprcal_total_s"] = total_s / runs;
    state.counters["lprcal_start_s"] = survey.summary.start_seconds;
    state.counters["ceres_over_total"] = total_s > 0.0 ? ceres_s / total_s : 0.0;
    state.counters["rms_error_m"] = errors.rms_m;  // lprcal's whole solve
    state.counters["max_error_m"] = errors.max_m;
    state.counters["converged"] =
        survey.summary.termination == TerminationType::kConvergence ? 1.0 : 0.0;
  }
  state.counters["lprcal_refine_s"] = refine_s / runs;
  state.counters["ceres_s"] = ceres_s / runs;
  state.counters["ceres_build_s"] = ceres_build_s / runs;
  state.counters["ceres_over_refine"] = refine_s > 0.0 ? ceres_s / refine_s : 0.0;
  state.counters["lm_iterations"] = lm_result.iterations;
  state.counters["ceres_iterations"] = ceres_result.iterations;
  state.counters["start_rms_error_m"] = transponder_rms_error(problem, start, oracle.truth);
  state.counters["lprcal_refine_rms_error_m"] =
      transponder_rms_error(problem, lprcal_refined, oracle.truth);
  state.counters["ceres_rms_error_m"] = transponder_rms_error(problem, ceres_refined, oracle.truth);
  state.counters["ceres_converged"] = ceres_result.converged ? 1.0 : 0.0;
  state.counters["cycles"] = problem.num_cycles();
  state.counters["transponders"] = problem.num_transponders();
  state.counters["observations"] = problem.num_obs();
  state.counters["peak_rss_mb"] = peak_rss_mb();
  state.counters["lprcal_refine_converged"] =
      lm_result.termination == TerminationType::kConvergence ? 1.0 : 0.0;
  state.SetLabel((with_solve
                      ? "lprcal solve " + std::string(to_string(survey.summary.termination)) + " " +
                            survey.summary.linear_solver + "; "
                      : std::string("lprcal refine only; ")) +
                 "ceres " + ceres_result.linear_solver + " " + ceres_result.report);
}
#endif

struct Kind {
  SiteKind kind;
  std::uint64_t solve_seed;  // the loop's start values have failed on some seeds; 5 works
};
constexpr Kind kKinds[] = {
    {SiteKind::kSeed, 1},
    {SiteKind::kHall, 1},
    {SiteKind::kLoop, 5},
};

void register_benchmarks() {
  for (const Kind& k : kKinds) {
    const std::string name =
        std::string("BM_Solve/") + to_string(k.kind) + "/" + std::to_string(k.solve_seed);
    benchmark::RegisterBenchmark(name.c_str(), BM_Solve, k.kind, k.solve_seed, 0, 0)
        ->Unit(benchmark::kMillisecond)
        ->UseRealTime();
  }
  // One thread against the default: the solver parallelises over cycles only from 20 000
  // cycles on (block_system.cc), so on these sites both must cost the same.
  for (const Kind& k : kKinds) {
    if (k.kind == SiteKind::kSeed) {
      continue;
    }
    const std::string name = std::string("BM_Solve/") + to_string(k.kind) + "/" +
                             std::to_string(k.solve_seed) + "/solver_threads:1";
    benchmark::RegisterBenchmark(name.c_str(), BM_Solve, k.kind, k.solve_seed, 1, 0)
        ->Unit(benchmark::kMillisecond)
        ->UseRealTime();
  }
  for (const Kind& k : kKinds) {
    const std::string name = std::string("BM_RefineFromTruth/") + to_string(k.kind);
    benchmark::RegisterBenchmark(name.c_str(), BM_RefineFromTruth, k.kind, 0)
        ->Unit(benchmark::kMillisecond)
        ->UseRealTime();
  }
  for (const Kind& k : kKinds) {
    if (k.kind == SiteKind::kSeed) {
      continue;
    }
    const std::string name =
        std::string("BM_RefineFromTruth/") + to_string(k.kind) + "/solver_threads:1";
    benchmark::RegisterBenchmark(name.c_str(), BM_RefineFromTruth, k.kind, 1)
        ->Unit(benchmark::kMillisecond)
        ->UseRealTime();
  }
  for (const Kind& k : kKinds) {
    for (const LinearSolverType type : {LinearSolverType::kDense, LinearSolverType::kCholmod}) {
      const std::string name =
          std::string("BM_SchurStep/") + to_string(k.kind) + "/" + to_string(type);
      benchmark::RegisterBenchmark(name.c_str(), BM_SchurStep, k.kind, type)
          ->Unit(benchmark::kMicrosecond)
          ->UseRealTime();
    }
  }
#ifdef LPRCAL_BENCH_HAVE_CERES
  // The paper's size: lprcal on one thread, as Ceres.
  benchmark::RegisterBenchmark("BM_CompareCeres/loop/5", BM_CompareCeres, SiteKind::kLoop,
                               std::uint64_t{5}, 1, false, true)
      ->Unit(benchmark::kMillisecond)
      ->UseRealTime()
      ->Iterations(3);
#endif
}

// The port (200 000 cycles, about 600 transponders, 1.4 M ranges): minutes and gigabytes with
// Ceres, so only with --large: the whole solve, the refinement alone, lprcal on every core,
// Ceres SPARSE_SCHUR on one.
void register_large_benchmarks() {
  // The whole solve of the port's route driven in fewer cycles (same 604 transponders), then
  // in its own 200 000: how the solve, start values included, grows with the drive.
  for (const int cycles : {20000, 50000, 0}) {
    const std::string name =
        std::string("BM_Solve/port/1") + (cycles > 0 ? "/cycles:" + std::to_string(cycles) : "");
    benchmark::RegisterBenchmark(name.c_str(), BM_Solve, SiteKind::kPort, std::uint64_t{1}, 0,
                                 cycles)
        ->Unit(benchmark::kMillisecond)
        ->UseRealTime()
        ->Iterations(1);
  }
  benchmark::RegisterBenchmark("BM_RefineFromTruth/port", BM_RefineFromTruth, SiteKind::kPort, 0)
      ->Unit(benchmark::kMillisecond)
      ->UseRealTime()
      ->Iterations(1);
  benchmark::RegisterBenchmark("BM_SchurStep/port/cholmod", BM_SchurStep, SiteKind::kPort,
                               LinearSolverType::kCholmod)
      ->Unit(benchmark::kMillisecond)
      ->UseRealTime();
#ifdef LPRCAL_BENCH_HAVE_CERES
  benchmark::RegisterBenchmark("BM_CompareCeres/port/1", BM_CompareCeres, SiteKind::kPort,
                               std::uint64_t{1}, 0, true, false)
      ->Unit(benchmark::kMillisecond)
      ->UseRealTime()
      ->Iterations(1);
#endif
}

// The container terminal (10^6 cycles, about 2000 transponders, issue 4's largest size): its
// whole solve takes many minutes and gigabytes, so only with --huge, never in CI or --large.
// First its route in fewer cycles (the same transponders), to see how the solve grows.
void register_huge_benchmarks() {
  for (const int cycles : {50000, 200000, 0}) {
    const std::string name = std::string("BM_Solve/terminal/1") +
                             (cycles > 0 ? "/cycles:" + std::to_string(cycles) : "");
    benchmark::RegisterBenchmark(name.c_str(), BM_Solve, SiteKind::kTerminal, std::uint64_t{1}, 0,
                                 cycles)
        ->Unit(benchmark::kMillisecond)
        ->UseRealTime()
        ->Iterations(1);
  }
}

}  // namespace
}  // namespace lprcal

int main(int argc, char** argv) {
  // As the lprcal program sets it, so that BM_Solve measures what `lprcal
  // solve` does; Ceres' runs in the same process get the same allocator.
  lprcal::keep_freed_memory_for_reuse();
  lprcal::register_benchmarks();
  // --large and --huge (ours, taken out before Google Benchmark sees the arguments) add the
  // port cases and the terminal cases.
  for (int i = 1; i < argc;) {
    const std::string flag = argv[i];
    if (flag == "--large") {
      lprcal::register_large_benchmarks();
    } else if (flag == "--huge") {
      lprcal::register_huge_benchmarks();
    } else {
      ++i;
      continue;
    }
    for (int j = i; j + 1 < argc; ++j) {
      argv[j] = argv[j + 1];
    }
    --argc;
  }
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) {
    return 1;
  }
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
