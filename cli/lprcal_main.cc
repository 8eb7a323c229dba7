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
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <optional>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

#include "client_commands.h"
#include "lprcal/error.h"
#include "lprcal/io.h"
#include "lprcal/memory.h"
#include "lprcal/report.h"
#include "lprcal/simulate.h"
#include "lprcal/solve.h"
#include "lprcal/trajectory.h"

namespace {

constexpr int kExitOk = 0;
constexpr int kExitNoConvergence = 1;
constexpr int kExitBadInput = 2;
constexpr int kExitOutputFailed = 3;

struct SolveArguments {
  std::vector<std::string> drives;  // --drive, once or more
  std::string drive;                // their names joined, for messages
  std::string site;
  std::string out;
  std::string trajectory;
  std::string report;
  std::string previous;
  std::string prior;  // --prior: an earlier table whose positions enter as priors
  std::string objective = "range";
  std::string loss = "cauchy";
  int threads = 0;
  bool quiet = false;
  // Continuous time, odometry and the free frame (docs/solver.md).
  std::string odometry;
  bool odometry_start_only = false;
  double knot_spacing_s = 0.0;
  double odometry_distance_sigma_m = lprcal::TrajectoryOptions{}.odometry_distance_sigma_m;
  double odometry_distance_sigma_fraction =
      lprcal::TrajectoryOptions{}.odometry_distance_sigma_fraction;
  double odometry_heading_sigma_rad = lprcal::TrajectoryOptions{}.odometry_heading_sigma_rad;
  double odometry_heading_sigma_per_m = lprcal::TrajectoryOptions{}.odometry_heading_sigma_per_m;
  std::string align;
  std::string align_model = "rigid";
  // Until the site file's [calibration] is read, the range corrections can be asked for here.
  std::string range_offset;
  bool range_scale = false;
};

struct SimulateArguments {
  std::string kind = "loop";
  std::uint64_t seed = 1;
  std::string out;
  double sigma = 0.03;
  std::string effects = "default";
  // Unset (NaN) ones keep the value of --effects.
  double multipath = std::nan("");
  double gross = std::nan("");
  double range_offset = std::nan("");
  double range_scale = std::nan("");
  double poll_share = std::nan("");
  bool asynchronous = false;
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
  options.trajectory.knot_spacing_s = args.knot_spacing_s;
  options.trajectory.odometry_distance_sigma_m = args.odometry_distance_sigma_m;
  options.trajectory.odometry_distance_sigma_fraction = args.odometry_distance_sigma_fraction;
  options.trajectory.odometry_heading_sigma_rad = args.odometry_heading_sigma_rad;
  options.trajectory.odometry_heading_sigma_per_m = args.odometry_heading_sigma_per_m;
  options.trajectory.odometry_residuals = !args.odometry_start_only;
  return options;
}

// The site as solved: the file, with the range corrections the command line adds.
lprcal::Site solve_site(const SolveArguments& args) {
  lprcal::Site site = lprcal::read_site_toml(args.site);
  if (args.range_scale) {
    site.range_scale = true;
  }
  if (args.range_offset == "global") {
    site.range_offset = lprcal::RangeOffsetModel::kGlobal;
  } else if (args.range_offset == "per_transponder") {
    site.range_offset = lprcal::RangeOffsetModel::kPerTransponder;
  } else if (args.range_offset == "per_drive") {
    site.range_offset = lprcal::RangeOffsetModel::kPerDrive;
  } else if (args.range_offset == "none") {
    site.range_offset = lprcal::RangeOffsetModel::kNone;
  }
  return site;
}

// The survey's range corrections as the report shows them.
std::vector<lprcal::RangeCorrection> report_corrections(const lprcal::Survey& survey) {
  std::vector<lprcal::RangeCorrection> corrections;
  for (const lprcal::RangeCalibrationResult& c : survey.range_calibration) {
    corrections.push_back({c.name, c.scope, c.value, c.sigma, c.unit});
  }
  return corrections;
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
  if (!args.odometry.empty()) {
    provenance.options +=
        ", odometry " + args.odometry + (args.odometry_start_only ? " (start values only)" : "");
  }
  if (!survey.free_frame.empty()) {
    provenance.options += "; " + survey.free_frame;
  }
  input.corrections = report_corrections(survey);
  provenance.solved_at = lprcal::report_utc_time(now);
  provenance.created_at = provenance.solved_at;
  return lprcal::render_report_html(input);
}

int run_solve(const SolveArguments& args) {
  for (std::size_t d = 1; d < args.drives.size(); ++d) {
    for (std::size_t e = 0; e < d; ++e) {
      std::error_code ignored;
      if (std::filesystem::weakly_canonical(args.drives[d], ignored) ==
          std::filesystem::weakly_canonical(args.drives[e], ignored)) {
        throw lprcal::InputError("command line", 0, "--drive",
                                 args.drives[d] + " is given twice: its ranges would count double");
      }
    }
  }
  std::vector<lprcal::Drive> drives;
  for (const std::string& path : args.drives) {
    drives.push_back(lprcal::read_drive_csv(path));
  }
  std::vector<std::int64_t> cycle_shift;
  const lprcal::Drive drive = lprcal::merge_drives(drives, &cycle_shift);
  lprcal::Site site = solve_site(args);
  if (!args.prior.empty()) {
    std::vector<std::string> notes;
    site.priors = lprcal::read_prior_csv(args.prior, &notes);
    for (const std::string& note : notes) {
      std::printf("prior: %s\n", note.c_str());
    }
    // A prior names a transponder of this site: one in the site file or ranged by the drive.
    for (const lprcal::TransponderPrior& prior : site.priors) {
      const bool ranged =
          std::any_of(drive.ranges.begin(), drive.ranges.end(),
                      [&](const lprcal::RangeMeasurement& r) { return r.transponder == prior.id; });
      if (!ranged) {
        std::printf("prior: %s:%d: transponder %d is not in the drive: its prior is unused\n",
                    prior.source.c_str(), prior.source_line, prior.id);
      }
    }
    if (!args.align.empty()) {
      throw lprcal::InputError("command line", 0, "--align",
                               "the priors of " + args.prior + " fix the frame already");
    }
  }
  if (drives.size() > 1) {
    // Another day's or vehicle's antenna and cables have their own delay: a
    // shared offset is what was asked for, but said, since it hides that.
    if (site.range_offset == lprcal::RangeOffsetModel::kGlobal) {
      std::printf(
          "drives: one range offset for all %zu drives (range_offset = \"per_drive\" "
          "estimates one for each)\n",
          drives.size());
    }
    if (!args.odometry.empty()) {
      throw lprcal::InputError("command line", 0, "--odometry",
                               "odometry belongs to one drive: give a single --drive with it");
    }
    for (std::size_t d = 1; d < drives.size(); ++d) {
      std::printf("drive %zu (%s): cycles renumbered by %+lld\n", d + 1, args.drives[d].c_str(),
                  static_cast<long long>(cycle_shift[d]));
    }
  }
  // A bad previous table is bad input, found before minutes of solving, not after.
  const std::vector<lprcal::TransponderResult> previous =
      args.previous.empty() ? std::vector<lprcal::TransponderResult>{}
                            : lprcal::read_table_csv(args.previous);
  std::optional<lprcal::Odometry> odometry;
  if (!args.odometry.empty()) {
    odometry = lprcal::read_odometry_csv(args.odometry);
  }
  const std::vector<lprcal::AlignmentPoint> align_points =
      args.align.empty() ? std::vector<lprcal::AlignmentPoint>{}
                         : lprcal::read_alignment_csv(args.align);
  // Refused before minutes of solving: only a free frame can be aligned.
  for (const lprcal::TransponderSpec& spec : site.transponders) {
    if (!args.align.empty() && (spec.x_m || spec.y_m)) {
      throw lprcal::InputError("command line", 0, "--align",
                               "the site's known coordinates fix the frame already (" + args.site +
                                   ", transponder " + std::to_string(spec.id) + ")");
    }
  }
  lprcal::Survey survey = lprcal::solve(drive, site, odometry ? &*odometry : nullptr,
                                        solve_options(args), stderr_progress(args.quiet));
  std::printf("%s\n", survey.summary.one_line().c_str());
  for (const lprcal::RangeCalibrationResult& c : survey.range_calibration) {
    std::printf("%s (%s): %.6f +- %.6f %s\n", c.name.c_str(), c.scope.c_str(), c.value, c.sigma,
                c.unit.c_str());
  }
  if (!survey.free_frame.empty()) {
    std::printf("frame: %s\n", survey.free_frame.c_str());
  }
  if (!args.align.empty() && survey.summary.usable()) {
    if (survey.free_frame.empty()) {
      throw lprcal::InputError("command line", 0, "--align",
                               "the site's known coordinates fix the frame already");
    }
    const bool handedness_free = !odometry || args.odometry_start_only;
    const lprcal::AlignmentResult alignment =
        lprcal::align_survey(align_points,
                             args.align_model == "helmert" ? lprcal::AlignmentModel::kHelmert
                                                           : lprcal::AlignmentModel::kRigid,
                             handedness_free, args.align, &survey);
    std::printf(
        "alignment to %s (%s): rotation %.6f rad, scale %.6f, shift %.4f %.4f m, rms %.4f m\n",
        args.align.c_str(), args.align_model.c_str(), alignment.rotation_rad, alignment.scale,
        alignment.tx_m, alignment.ty_m, alignment.rms_m);
    for (const lprcal::AlignmentResidual& r : alignment.residuals) {
      std::printf("  transponder %d: dx %+.4f m, dy %+.4f m, |d| %.4f m\n", r.id, r.dx_m, r.dy_m,
                  std::hypot(r.dx_m, r.dy_m));
    }
  }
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
  if (!survey.range_calibration.empty()) {
    // Next to the table, written with it: the offset and scale its positions rest on.
    const std::filesystem::path table(args.out);
    outputs.push_back({(table.parent_path() / "calibration.json").string(),
                       lprcal::format_calibration_json(survey)});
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
    throw lprcal::InputError(
        "command line", 0, "--kind",
        "unknown kind '" + args.kind + "' (hall, loop, seed, straight, port, terminal)");
  }
  options.seed = args.seed;
  options.range_sigma_m = args.sigma;
  if (!lprcal::apply_effects(args.effects, &options)) {
    throw lprcal::InputError("command line", 0, "--effects",
                             "unknown effects '" + args.effects + "' (default, clean, real)");
  }
  auto override_with = [](double given, double* value) {
    if (!std::isnan(given)) {
      *value = given;
    }
  };
  override_with(args.multipath, &options.multipath_fraction);
  override_with(args.gross, &options.gross_outlier_probability);
  override_with(args.range_offset, &options.range_offset_m);
  override_with(args.range_scale, &options.range_scale);
  override_with(args.poll_share, &options.poll_share);
  options.asynchronous = args.asynchronous;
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
      // Ambiguous or conflicting: either place may be the truth, and neither is a survey.
      if (row.status == lprcal::TransponderStatus::kAmbiguous ||
          row.status == lprcal::TransponderStatus::kConflicting) {
        error = std::min(
            error, std::hypot(row.x_alt_m - truth[row.id]->x_m, row.y_alt_m - truth[row.id]->y_m));
      } else if (row.status != lprcal::TransponderStatus::kKnown) {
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
        "(tolerance %.3f m; ambiguous and conflicting ones not counted, their error is the "
        "nearer place's)\n",
        std::sqrt(sum_squares / compared), max_error, compared, simulation.site.tolerance_m);
  }
  return survey.summary.usable() ? kExitOk : kExitNoConvergence;
}

}  // namespace

int main(int argc, char** argv) {
  // A short-lived process whose solve is its work: freed memory is kept for
  // the next block (lprcal/memory.h; the full port's solve 0.85x).
  lprcal::keep_freed_memory_for_reuse();
  CLI::App app{"lprcal: survey LPR transponders from the ranges of one reference drive"};
  app.set_version_flag("--version", std::string("lprcal ") + LPRCAL_VERSION);
  app.require_subcommand(1);

  SolveArguments solve_args;
  CLI::App* solve = app.add_subcommand("solve", "Compute the transponder table from a drive");
  solve
      ->add_option("--drive", solve_args.drives,
                   "Drive CSV (docs/formats.md); more than once: drives solved together")
      ->required();
  solve->add_option("--site", solve_args.site, "Site TOML (docs/formats.md)")->required();
  solve->add_option("--out", solve_args.out, "Transponder table CSV to write")->required();
  solve->add_option("--trajectory", solve_args.trajectory, "Also write the antenna trajectory CSV");
  solve->add_option("--report", solve_args.report,
                    "Also write the calibration report, one HTML file (docs/report.md)");
  solve->add_option("--previous", solve_args.previous,
                    "--report: an earlier table CSV to find moved transponders in");
  solve->add_option("--prior", solve_args.prior,
                    "An earlier table CSV: its positions and sigmas hold those transponders "
                    "(docs/solver.md, Priors)");
  solve
      ->add_option("--objective", solve_args.objective,
                   "range (robust, default) or seed (the paper's F)")
      ->check(CLI::IsMember({"range", "seed"}));
  solve->add_option("--loss", solve_args.loss, "Robust loss of the range objective")
      ->check(CLI::IsMember({"cauchy", "huber", "none"}));
  solve->add_option("--threads", solve_args.threads, "Worker threads (0: all cores)")
      ->check(CLI::Range(0, 64));
  solve->add_flag("--quiet", solve_args.quiet, "No progress lines on stderr");
  solve->add_option("--odometry", solve_args.odometry,
                    "Odometry CSV time_s,distance_m,heading_change_rad (docs/formats.md)");
  solve->add_flag("--odometry-start-only", solve_args.odometry_start_only,
                  "Use the odometry for the start values only, not in the solve");
  solve
      ->add_option("--knot-spacing", solve_args.knot_spacing_s,
                   "Seconds between knots of the continuous path (0: from the data)")
      ->check(CLI::NonNegativeNumber);
  solve
      ->add_option("--odometry-distance-sigma", solve_args.odometry_distance_sigma_m,
                   "Odometry distance sigma per knot interval, metres")
      ->check(CLI::PositiveNumber);
  solve
      ->add_option("--odometry-distance-fraction", solve_args.odometry_distance_sigma_fraction,
                   "... plus this fraction of the distance")
      ->check(CLI::NonNegativeNumber);
  solve
      ->add_option("--odometry-heading-sigma", solve_args.odometry_heading_sigma_rad,
                   "Odometry heading-change sigma per knot interval, rad")
      ->check(CLI::PositiveNumber);
  solve
      ->add_option("--odometry-heading-per-m", solve_args.odometry_heading_sigma_per_m,
                   "... plus this many rad per metre travelled")
      ->check(CLI::NonNegativeNumber);
  solve->add_option("--align", solve_args.align,
                    "Free frame: fit the result to surveyed points CSV transponder,x_m,y_m");
  solve->add_option("--align-model", solve_args.align_model, "rigid or helmert")
      ->check(CLI::IsMember({"rigid", "helmert"}));
  solve
      ->add_option("--range-offset", solve_args.range_offset,
                   "Estimate a range offset: none, global, per_transponder or per_drive")
      ->check(CLI::IsMember({"none", "global", "per_transponder", "per_drive"}));
  solve->add_flag("--range-scale", solve_args.range_scale, "Estimate one range scale factor");

  SimulateArguments sim_args;
  CLI::App* simulate = app.add_subcommand("simulate", "Write a simulated drive, site and truth");
  simulate
      ->add_option("--kind", sim_args.kind,
                   "hall, loop, seed, straight, port or terminal (docs/simulator.md)")
      ->check(CLI::IsMember({"hall", "loop", "seed", "straight", "port", "terminal"}));
  simulate->add_option("--seed", sim_args.seed, "Random seed");
  simulate->add_option("--out", sim_args.out, "Directory for drive.csv, site.toml, truth*.csv")
      ->required();
  simulate->add_option("--sigma", sim_args.sigma, "Range noise, metres")
      ->check(CLI::Range(0.0, 1.0));
  simulate->add_flag("--asynchronous", sim_args.asynchronous,
                     "Every range at its own instant, no cycle column (docs/simulator.md)");
  simulate
      ->add_option("--effects", sim_args.effects,
                   "Real-world effects: default, clean or real (docs/simulator.md)")
      ->check(CLI::IsMember({"default", "clean", "real"}));
  simulate->add_option("--multipath", sim_args.multipath, "Fraction of ranges in multipath bursts")
      ->check(CLI::Range(0.0, 0.5));
  simulate->add_option("--gross", sim_args.gross, "Probability of a gross outlier per range")
      ->check(CLI::Range(0.0, 0.5));
  simulate->add_option("--range-offset", sim_args.range_offset, "Constant range offset, metres")
      ->check(CLI::Range(-10.0, 10.0));
  simulate->add_option("--range-scale", sim_args.range_scale, "Range scale factor")
      ->check(CLI::Range(0.9, 1.1));
  simulate
      ->add_option("--poll-share", sim_args.poll_share,
                   "Share of the cycle over which its ranges are polled one after another")
      ->check(CLI::Range(0.0, 0.99));

  SimulateArguments demo_args;
  CLI::App* demo =
      app.add_subcommand("demo", "Simulate the default site, solve it, compare with the truth");
  demo->add_option("--kind", demo_args.kind, "hall, loop, seed or straight")
      ->check(CLI::IsMember({"hall", "loop", "seed", "straight"}));
  demo->add_option("--seed", demo_args.seed, "Random seed");
  demo->add_option("--effects", demo_args.effects, "Real-world effects: default, clean or real")
      ->check(CLI::IsMember({"default", "clean", "real"}));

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
      for (const std::string& path : solve_args.drives) {
        solve_args.drive += (solve_args.drive.empty() ? "" : " + ") + path;
      }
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
