// Several drives of one site in one solve (`lprcal solve --drive A --drive B`):
// the cycles of each kept apart, and the input rules of the combination.

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "lprcal/error.h"
#include "lprcal/io.h"
#include "lprcal/simulate.h"
#include "lprcal/solve.h"
#include "lprcal/trajectory.h"
#include "support/test_support.h"

namespace lprcal {
namespace {

namespace fs = std::filesystem;

// The hall drive cut in two at cycle 2000, the second part numbered from 1
// again and its clock restarted, as two days' files would be.
void split(const Drive& whole, Drive* first, Drive* second) {
  first->ranges.clear();
  second->ranges.clear();
  first->source = "day1.csv";
  second->source = "day2.csv";
  for (Drive* part : {first, second}) {
    part->has_time = whole.has_time;
    part->has_level = whole.has_level;
    part->has_error_code = whole.has_error_code;
  }
  for (const RangeMeasurement& r : whole.ranges) {
    if (r.cycle <= 2000) {
      first->ranges.push_back(r);
    } else {
      RangeMeasurement later = r;
      later.cycle -= 2000;
      later.time_s -= 200.0;
      second->ranges.push_back(later);
    }
  }
}

TEST(SeveralDrives, CyclesAndTimesAreKeptApart) {
  SimulationOptions options;
  options.kind = SiteKind::kHall;
  options.seed = 1;
  const Simulation simulation = simulate(options);
  Drive first;
  Drive second;
  split(simulation.drive, &first, &second);
  std::vector<std::int64_t> shift;
  const Drive merged = merge_drives({first, second}, &shift);
  ASSERT_EQ(shift.size(), 2U);
  EXPECT_EQ(shift[0], 0);
  EXPECT_EQ(shift[1], 2000);
  EXPECT_EQ(merged.source, "day1.csv + day2.csv");
  ASSERT_EQ(merged.ranges.size(), first.ranges.size() + second.ranges.size());
  // No cycle of the second drive meets one of the first, and its clock runs on after a gap.
  std::set<std::int64_t> first_cycles;
  double first_end = -1e300;
  for (std::size_t i = 0; i < first.ranges.size(); ++i) {
    first_cycles.insert(merged.ranges[i].cycle);
    first_end = std::max(first_end, merged.ranges[i].time_s);
  }
  for (std::size_t i = first.ranges.size(); i < merged.ranges.size(); ++i) {
    EXPECT_EQ(first_cycles.count(merged.ranges[i].cycle), 0U) << merged.ranges[i].cycle;
    EXPECT_GE(merged.ranges[i].time_s, first_end + 59.0);
    EXPECT_EQ(merged.ranges[i].source_line, second.ranges[i - first.ranges.size()].source_line);
  }

  // Solved together, the two days give the survey of the whole drive.
  const Survey together = solve(merged, simulation.site, SolveOptions{});
  const Survey whole = solve(simulation.drive, simulation.site, SolveOptions{});
  ASSERT_TRUE(together.summary.usable()) << together.summary.one_line();
  ASSERT_TRUE(whole.summary.usable()) << whole.summary.one_line();
  ASSERT_EQ(together.transponders.size(), whole.transponders.size());
  for (std::size_t t = 0; t < whole.transponders.size(); ++t) {
    const TransponderResult& a = together.transponders[t];
    const TransponderResult& b = whole.transponders[t];
    EXPECT_EQ(a.status, b.status) << a.id;
    EXPECT_LT(std::hypot(a.x_m - b.x_m, a.y_m - b.y_m), 0.002) << a.id;
  }
}

const RangeCalibrationResult* offset_of(const Survey& survey, const std::string& scope) {
  for (const RangeCalibrationResult& r : survey.range_calibration) {
    if (r.name == "range offset" && r.scope == scope) {
      return &r;
    }
  }
  return nullptr;
}

// Two days with different antenna cables: the hall drive with a 0.2 m offset,
// its second day's ranges 0.15 m longer still. range_offset = "per_drive"
// finds each day's offset within 3 sigma. (One shared offset settles between
// them and the solve is refused as inconsistent, docs/formats.md; not solved
// here, it takes 25 s, ten minutes under the sanitizers.)
TEST(SeveralDrives, EachDriveHasItsOwnOffsetWhereAsked) {
  SimulationOptions options;
  options.kind = SiteKind::kHall;
  options.seed = 1;
  options.range_offset_m = 0.2;
  const Simulation simulation = simulate(options);
  Drive first;
  Drive second;
  split(simulation.drive, &first, &second);
  for (RangeMeasurement& r : second.ranges) {
    r.range_m += 0.15;
  }
  const Drive merged = merge_drives({first, second});
  ASSERT_EQ(merged.parts.size(), 2U);
  EXPECT_EQ(merged.parts[1].source, "day2.csv");
  EXPECT_EQ(merged.parts[1].first_cycle, merged.parts[0].last_cycle + 1);

  Site site = simulation.site;
  site.range_offset = RangeOffsetModel::kPerDrive;
  const Survey each = solve(merged, site, SolveOptions{});
  ASSERT_TRUE(each.summary.usable()) << each.summary.one_line();
  ASSERT_EQ(each.range_calibration.size(), 2U);
  const RangeCalibrationResult* day1 = offset_of(each, "drive day1.csv");
  const RangeCalibrationResult* day2 = offset_of(each, "drive day2.csv");
  ASSERT_NE(day1, nullptr);
  ASSERT_NE(day2, nullptr);
  EXPECT_GT(day1->sigma, 0.0);
  EXPECT_GT(day2->sigma, 0.0);
  EXPECT_LE(std::abs(day1->value - 0.2), 3.0 * day1->sigma) << day1->value << " +- " << day1->sigma;
  EXPECT_LE(std::abs(day2->value - 0.35), 3.0 * day2->sigma)
      << day2->value << " +- " << day2->sigma;
  EXPECT_NE(each.summary.one_line().find("drive day2.csv"), std::string::npos)
      << each.summary.one_line();
  const testing::SurveyErrors each_errors = testing::survey_errors(each, simulation);
  EXPECT_EQ(each_errors.missing, 0);
  EXPECT_LE(each_errors.max_m, 0.03);

  std::printf("[per drive] %s\n", each.summary.one_line().c_str());
  // The two days' offsets differ by what was added, which no shared offset holds.
  EXPECT_LE(std::abs((day2->value - day1->value) - 0.15),
            3.0 * std::hypot(day1->sigma, day2->sigma));
}

// A single drive's own offset is the global one.
TEST(SeveralDrives, OneDrivesOwnOffsetIsTheGlobalOne) {
  SimulationOptions options;
  options.kind = SiteKind::kSeed;
  options.seed = 1;
  options.range_offset_m = 0.2;
  const Simulation simulation = simulate(options);
  ASSERT_TRUE(simulation.drive.parts.empty());
  Site site = simulation.site;
  site.range_offset = RangeOffsetModel::kGlobal;
  const Survey global = solve(simulation.drive, site, SolveOptions{});
  site.range_offset = RangeOffsetModel::kPerDrive;
  const Survey own = solve(simulation.drive, site, SolveOptions{});
  ASSERT_TRUE(global.summary.usable()) << global.summary.one_line();
  ASSERT_TRUE(own.summary.usable()) << own.summary.one_line();
  ASSERT_EQ(own.range_calibration.size(), 1U);
  ASSERT_EQ(global.range_calibration.size(), 1U);
  EXPECT_EQ(own.range_calibration[0].scope, "all transponders");
  EXPECT_DOUBLE_EQ(own.range_calibration[0].value, global.range_calibration[0].value);
  EXPECT_DOUBLE_EQ(own.range_calibration[0].sigma, global.range_calibration[0].sigma);
}

TEST(SeveralDrives, AnAsynchronousDriveIsSolvedAlone) {
  Drive cycles;
  cycles.source = "cycles.csv";
  cycles.ranges.push_back(RangeMeasurement{.transponder = 1, .range_m = 5.0, .cycle = 1});
  Drive asynchronous = cycles;
  asynchronous.source = "async.csv";
  asynchronous.has_cycle = false;
  try {
    merge_drives({cycles, asynchronous});
    FAIL() << "merged an asynchronous drive";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), "async.csv");
    EXPECT_EQ(e.field(), "cycle");
    EXPECT_NE(std::string(e.what()).find("solved alone"), std::string::npos) << e.what();
  }
  // Alone it stays as it was.
  EXPECT_FALSE(merge_drives({asynchronous}).has_cycle);
  EXPECT_EQ(merge_drives({asynchronous}).source, "async.csv");
}

// Odometry would make solve() join the merged drives into one continuous
// path across the gap between them: refused by name, whoever calls it.
TEST(SeveralDrives, OdometryWithSeveralDrivesIsRefusedBySolve) {
  SimulationOptions options;
  options.kind = SiteKind::kHall;
  options.seed = 1;
  const Simulation simulation = simulate(options);
  Drive first;
  Drive second;
  split(simulation.drive, &first, &second);
  const Drive merged = merge_drives({first, second});
  Odometry odometry;
  odometry.source = "odometry.csv";
  odometry.steps.push_back({.time_s = 1.0, .distance_m = 0.5, .heading_change_rad = 0.0});
  try {
    solve(merged, simulation.site, &odometry, SolveOptions{}, {});
    FAIL() << "solved several drives along one odometry";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), "day1.csv + day2.csv");
    EXPECT_NE(std::string(e.what()).find("takes one drive"), std::string::npos) << e.what();
  }
}

struct CommandRun {
  int exit_code = -1;
  std::string err;
};

CommandRun run_lprcal(const std::string& arguments, const fs::path& dir) {
  const fs::path err = dir / "stderr.txt";
  const std::string command = std::string(LPRCAL_BIN_DIR) + "/lprcal " + arguments + " >" +
                              (dir / "stdout.txt").string() + " 2>" + err.string();
  const int status = std::system(command.c_str());
  CommandRun run;
  run.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  std::ifstream in(err);
  std::stringstream text;
  text << in.rdbuf();
  run.err = text.str();
  return run;
}

// The command line's rules for several --drive: bad combinations are refused
// before any solving, with one line naming the file and field.
TEST(SeveralDrives, CommandLineRules) {
  const fs::path dir = fs::temp_directory_path() / ("lprcal-drives-" + std::to_string(getpid()));
  fs::create_directories(dir);
  const std::string drive = (dir / "a.csv").string();
  const std::string other = (dir / "b.csv").string();
  const std::string site = (dir / "site.toml").string();
  const std::string site_offset = (dir / "offset.toml").string();
  const std::string table = (dir / "table.csv").string();
  const std::string body = "cycle,transponder,range_m\n1,1,10.0\n1,2,11.0\n1,3,12.0\n";
  std::ofstream(drive) << body;
  std::ofstream(other) << body;
  const std::string site_text =
      "[site]\nname = \"t\"\nantenna_height_m = 2.0\ntransponder_height_m = 4.0\n"
      "tolerance_m = 0.15\nrange_sigma_m = 0.03\n";
  std::ofstream(site) << site_text;
  std::ofstream(site_offset) << site_text << "\n[calibration]\nrange_offset = \"global\"\n";

  const CommandRun twice = run_lprcal("solve --quiet --drive " + drive + " --drive " + drive +
                                          " --site " + site + " --out " + table,
                                      dir);
  EXPECT_EQ(twice.exit_code, 2) << twice.err;
  EXPECT_EQ(twice.err, "lprcal: command line: field '--drive': " + drive +
                           " is given twice: its ranges would count double\n");

  // One offset shared by several drives is taken, and said (the three-range
  // drives then fail to solve, which is not the point here).
  const CommandRun offset = run_lprcal("solve --quiet --drive " + drive + " --drive " + other +
                                           " --site " + site_offset + " --out " + table,
                                       dir);
  EXPECT_EQ(offset.err.find("calibration.range_offset"), std::string::npos) << offset.err;
  std::ifstream said(dir / "stdout.txt");
  std::stringstream out;
  out << said.rdbuf();
  EXPECT_NE(out.str().find("drives: one range offset for all 2 drives"), std::string::npos)
      << out.str();

  std::ofstream(other) << "transponder,range_m,time_s\n1,10.0,0.5\n";
  const CommandRun mixed = run_lprcal("solve --quiet --drive " + drive + " --drive " + other +
                                          " --site " + site + " --out " + table,
                                      dir);
  EXPECT_EQ(mixed.exit_code, 2) << mixed.err;
  EXPECT_NE(mixed.err.find("lprcal: " + other + ": field 'cycle': an asynchronous drive"),
            std::string::npos)
      << mixed.err;

  // A bad row in the second drive is named by its own file and line.
  std::ofstream(other) << "cycle,transponder,range_m\n1,1,10.0\n2,x,11.0\n";
  const CommandRun bad = run_lprcal("solve --quiet --drive " + drive + " --drive " + other +
                                        " --site " + site + " --out " + table,
                                    dir);
  EXPECT_EQ(bad.exit_code, 2) << bad.err;
  EXPECT_NE(bad.err.find("lprcal: " + other + ":3: field 'transponder'"), std::string::npos)
      << bad.err;
  EXPECT_FALSE(fs::exists(table));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace lprcal
