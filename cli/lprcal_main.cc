// lprcal: the command line of the survey solver.
//   lprcal solve     ranges of one drive + site file -> transponder table
//   lprcal simulate  a simulated site, drive and truth, for trials and tests
//   lprcal demo      simulate the default site, solve it, compare with the truth
//   lprcal status|record|drives|import|export|calibrate|calibrations|table|
//          write|rollback|compare|report   talk to a running lprcald (client_commands.h)
// Exit status: 0 done, 1 the solve did not converge (or lprcald refused), 2 bad
// input (one line on stderr names file, line and field), 3 an output could not
// be written, 4 lprcald could not be reached.

#include <CLI/CLI.hpp>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

#include "client_commands.h"
#include "lprcal/error.h"
#include "lprcal/io.h"
#include "lprcal/report.h"
#include "lprcal/simulate.h"
#include "lprcal/solve.h"

namespace {

constexpr int kExitOk = 0;
constexpr int kExitNoConvergence = 1;
constexpr int kExitBadInput = 2;
constexpr int kExitOutputFailed = 3;

struct SolveArguments {
  std::string drive;
  std::string site;
  std::string out;
  std::string trajectory;
  std::string report;
  std::string previous;
  std::string objective = "range";
  std::string loss = "cauchy";
  int threads = 0;
  bool quiet = false;
};

struct SimulateArguments {
  std::string kind = "loop";
  std::uint64_t seed = 1;
  std::string out;
  double sigma = 0.03;
  double multipath = 0.05;
};

// Prints stage progress once a solve has run for a while, so short runs stay quiet.
lprcal::ProgressCallback stderr_progress(bool quiet) {
  if (quiet) {
    return {};
  }
  const auto started = std::chrono::steady_clock::now();
  return [started](const std::string& stage, double fraction) {
    const double elapsed =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
    if (elapsed > 2.0) {
      std::fprintf(stderr, "lprcal: %s (%.0f %%, %.1f s)\n", stage.c_str(), 100.0 * fraction,
                   elapsed);
    }
  };
}

lprcal::SolveOptions solve_options(const SolveArguments& args) {
  lprcal::SolveOptions options;
  options.objective =
      args.objective == "seed" ? lprcal::Objective::kSeed : lprcal::Objective::kRange;
  if (args.loss == "huber") {
    options.loss = lprcal::Loss::kHuber;
  } else if (args.loss == "none") {
    options.loss = lprcal::Loss::kNone;
  }
  options.threads = args.threads;
  return options;
}

// The calibration report of an offline solve (docs/report.md).
std::string solve_report(const SolveArguments& args, const lprcal::Drive& drive,
                         const lprcal::Site& site, const lprcal::Survey& survey,
                         const std::vector<lprcal::TransponderResult>& previous) {
  lprcal::ReportInput input;
  input.drive = &drive;
  input.site = &site;
  input.survey = &survey;
  if (!args.previous.empty()) {
    input.previous = &previous;
    input.previous_source = args.previous;
  }
  const double now =
      std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  lprcal::ReportProvenance& provenance = input.provenance;
  provenance.program_version = LPRCAL_VERSION;
  provenance.drive = args.drive;
  provenance.site_source = args.site;
  provenance.site_text = lprcal::read_file(args.site);
  provenance.options =
      "objective " + args.objective + ", loss " + args.loss + ", threads " +
      (args.threads == 0 ? std::string("all cores") : std::to_string(args.threads));
  provenance.solved_at = lprcal::report_utc_time(now);
  provenance.created_at = provenance.solved_at;
  return lprcal::render_report_html(input);
}

int run_solve(const SolveArguments& args) {
  const lprcal::Drive drive = lprcal::read_drive_csv(args.drive);
  const lprcal::Site site = lprcal::read_site_toml(args.site);
  // A bad previous table is bad input, found before minutes of solving, not after.
  const std::vector<lprcal::TransponderResult> previous =
      args.previous.empty() ? std::vector<lprcal::TransponderResult>{}
                            : lprcal::read_table_csv(args.previous);
  const lprcal::Survey survey =
      lprcal::solve(drive, site, solve_options(args), stderr_progress(args.quiet));
  std::printf("%s\n", survey.summary.one_line().c_str());
  if (!survey.summary.usable()) {
    // The report of a refused survey says why, with the drive's pictures;
    // it is written although the table is not.
    if (!args.report.empty()) {
      lprcal::write_file_atomic(args.report, solve_report(args, drive, site, survey, previous));
    }
    std::fprintf(stderr, "lprcal: %s: no table written%s: %s\n", args.drive.c_str(),
                 args.report.empty() ? "" : " (the report says why)",
                 survey.summary.message.c_str());
    return kExitNoConvergence;
  }
  std::vector<std::pair<std::string, std::string>> outputs{
      {args.out, lprcal::format_table_csv(survey)}};
  if (!args.trajectory.empty()) {
    outputs.push_back({args.trajectory, lprcal::format_trajectory_csv(survey)});
  }
  if (!args.report.empty()) {
    outputs.push_back({args.report, solve_report(args, drive, site, survey, previous)});
  }
  lprcal::write_files_atomic(outputs);
  return kExitOk;
}

lprcal::Simulation run_simulation(const SimulateArguments& args) {
  lprcal::SimulationOptions options;
  if (!lprcal::parse_site_kind(args.kind, &options.kind)) {
    throw lprcal::InputError("command line", 0, "--kind",
                             "unknown kind '" + args.kind + "' (hall, loop, seed, straight)");
  }
  options.seed = args.seed;
  options.range_sigma_m = args.sigma;
  options.multipath_fraction = args.multipath;
  return lprcal::simulate(options);
}

int run_simulate(const SimulateArguments& args) {
  const lprcal::Simulation simulation = run_simulation(args);
  std::error_code error;
  std::filesystem::create_directories(args.out, error);
  if (error) {
    throw std::system_error(error, "cannot create " + args.out);
  }
  const std::filesystem::path dir(args.out);
  lprcal::write_files_atomic(
      {{(dir / "drive.csv").string(), lprcal::format_drive_csv(simulation.drive)},
       {(dir / "site.toml").string(), lprcal::format_site_toml(simulation.site)},
       {(dir / "truth.csv").string(), lprcal::format_truth_csv(simulation.truth)},
       {(dir / "truth_trajectory.csv").string(),
        lprcal::format_truth_trajectory_csv(simulation.truth_trajectory)}});
  std::printf("simulated %s (seed %llu): %zu transponders, %zu cycles, %zu ranges -> %s\n",
              args.kind.c_str(), static_cast<unsigned long long>(args.seed),
              simulation.truth.size(), simulation.truth_trajectory.size(),
              simulation.drive.ranges.size(), args.out.c_str());
  return kExitOk;
}

int run_demo(const SimulateArguments& args) {
  const lprcal::Simulation simulation = run_simulation(args);
  std::printf("lprcal demo: simulated '%s': %zu transponders, %zu cycles, %zu ranges\n",
              simulation.site.name.c_str(), simulation.truth.size(),
              simulation.truth_trajectory.size(), simulation.drive.ranges.size());
  const lprcal::Survey survey = lprcal::solve(simulation.drive, simulation.site,
                                              lprcal::SolveOptions{}, stderr_progress(false));
  std::map<long long, const lprcal::TruePosition*> truth;
  for (const auto& t : simulation.truth) {
    truth[t.key] = &t;
  }
  std::printf("\n%11s %-12s %11s %11s %9s %9s %9s\n", "transponder", "status", "x_m", "y_m",
              "r95_m", "error_m", "used");
  double max_error = 0.0;
  double sum_squares = 0.0;
  int compared = 0;
  for (const auto& row : survey.transponders) {
    double error = std::nan("");
    if (std::isfinite(row.x_m) && truth.count(row.id) != 0) {
      error = std::hypot(row.x_m - truth[row.id]->x_m, row.y_m - truth[row.id]->y_m);
      if (row.status != lprcal::TransponderStatus::kKnown) {
        max_error = std::max(max_error, error);
        sum_squares += error * error;
        ++compared;
      }
    }
    std::printf("%11d %-12s %11.4f %11.4f %9.4f %9.4f %9d\n", row.id, lprcal::to_string(row.status),
                row.x_m, row.y_m, row.error_radius95_m, error, row.ranges_used);
  }
  std::printf("\n%s\n", survey.summary.one_line().c_str());
  if (compared > 0) {
    std::printf(
        "error against the simulated truth: rms %.4f m, max %.4f m over %d transponders "
        "(tolerance %.3f m)\n",
        std::sqrt(sum_squares / compared), max_error, compared, simulation.site.tolerance_m);
  }
  return survey.summary.usable() ? kExitOk : kExitNoConvergence;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"lprcal: survey LPR transponders from the ranges of one reference drive"};
  app.set_version_flag("--version", std::string("lprcal ") + LPRCAL_VERSION);
  app.require_subcommand(1);

  SolveArguments solve_args;
  CLI::App* solve = app.add_subcommand("solve", "Compute the transponder table from a drive");
  solve->add_option("--drive", solve_args.drive, "Drive CSV (docs/formats.md)")->required();
  solve->add_option("--site", solve_args.site, "Site TOML (docs/formats.md)")->required();
  solve->add_option("--out", solve_args.out, "Transponder table CSV to write")->required();
  solve->add_option("--trajectory", solve_args.trajectory, "Also write the antenna trajectory CSV");
  solve->add_option("--report", solve_args.report,
                    "Also write the calibration report, one HTML file (docs/report.md)");
  solve->add_option("--previous", solve_args.previous,
                    "--report: an earlier table CSV to find moved transponders in");
  solve
      ->add_option("--objective", solve_args.objective,
                   "range (robust, default) or seed (the paper's F)")
      ->check(CLI::IsMember({"range", "seed"}));
  solve->add_option("--loss", solve_args.loss, "Robust loss of the range objective")
      ->check(CLI::IsMember({"cauchy", "huber", "none"}));
  solve->add_option("--threads", solve_args.threads, "Worker threads (0: all cores)")
      ->check(CLI::Range(0, 64));
  solve->add_flag("--quiet", solve_args.quiet, "No progress lines on stderr");

  SimulateArguments sim_args;
  CLI::App* simulate = app.add_subcommand("simulate", "Write a simulated drive, site and truth");
  simulate->add_option("--kind", sim_args.kind, "hall, loop, seed or straight")
      ->check(CLI::IsMember({"hall", "loop", "seed", "straight"}));
  simulate->add_option("--seed", sim_args.seed, "Random seed");
  simulate->add_option("--out", sim_args.out, "Directory for drive.csv, site.toml, truth*.csv")
      ->required();
  simulate->add_option("--sigma", sim_args.sigma, "Range noise, metres")
      ->check(CLI::Range(0.0, 1.0));
  simulate->add_option("--multipath", sim_args.multipath, "Fraction of ranges in multipath bursts")
      ->check(CLI::Range(0.0, 0.5));

  SimulateArguments demo_args;
  CLI::App* demo =
      app.add_subcommand("demo", "Simulate the default site, solve it, compare with the truth");
  demo->add_option("--kind", demo_args.kind, "hall, loop, seed or straight")
      ->check(CLI::IsMember({"hall", "loop", "seed", "straight"}));
  demo->add_option("--seed", demo_args.seed, "Random seed");

  lprcal::ClientArguments client_args;
  lprcal::add_client_commands(app, client_args);

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::fprintf(stderr, "lprcal: command line: %s\n", e.what());
    return kExitBadInput;
  }

  try {
    if (*solve) {
      return run_solve(solve_args);
    }
    if (*simulate) {
      return run_simulate(sim_args);
    }
    if (*demo) {
      return run_demo(demo_args);
    }
    if (const std::optional<int> code = lprcal::run_client_command(app, client_args)) {
      return *code;
    }
  } catch (const lprcal::InputError& e) {
    std::fprintf(stderr, "lprcal: %s\n", e.what());
    return kExitBadInput;
  } catch (const std::system_error& e) {
    std::fprintf(stderr, "lprcal: %s\n", e.what());
    return kExitOutputFailed;
  }
  return kExitBadInput;
}
