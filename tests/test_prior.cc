// Priors (`lprcal solve --prior T.csv`): an earlier table holds its
// transponders by their sigmas, so a short drive adds a new transponder to a
// surveyed site. Input rules of the prior table, the solve with priors, and a
// prior the ranges contradict.

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "lprcal/error.h"
#include "lprcal/io.h"
#include "lprcal/simulate.h"
#include "lprcal/solve.h"

namespace lprcal {
namespace {

constexpr const char* kHeader =
    "transponder,x_m,y_m,z_m,sigma_x_m,sigma_y_m,error_radius95_m,ranges_used,ranges_rejected,"
    "rms_residual_m,status,x_alt_m,y_alt_m\n";

InputError prior_error(const std::string& text) {
  std::vector<std::string> notes;
  try {
    parse_prior_csv(text, "old.csv", &notes);
  } catch (const InputError& e) {
    return e;
  }
  ADD_FAILURE() << "no error for:\n" << text;
  return InputError("", 0, "", "");
}

TEST(PriorTable, TakesUsableRowsAndSkipsAmbiguousAndUnobservableWithANote) {
  const std::string text = std::string(kHeader) +
                           "1,10.0,20.0,5.0,0.004,0.005,0.01,100,0,0.03,ok,,\n"
                           "2,11.0,21.0,5.0,0.030,0.040,0.2,50,1,0.03,poor,,\n"
                           "3,12.0,22.0,5.0,0.01,0.01,0.05,40,0,0.03,ambiguous,12.5,23.0\n"
                           "4,,,5.0,,,,3,0,,unobservable,,\n"
                           "5,1.0,2.0,5.0,0.0000,0.0000,0.0000,90,0,0.03,known,,\n";
  std::vector<std::string> notes;
  const std::vector<TransponderPrior> priors = parse_prior_csv(text, "old.csv", &notes);
  ASSERT_EQ(priors.size(), 3U);
  // A known row: sigma 0, held exactly again.
  EXPECT_EQ(priors[2].id, 5);
  EXPECT_DOUBLE_EQ(priors[2].sigma_x_m, 0.0);
  EXPECT_EQ(priors[0].id, 1);
  EXPECT_DOUBLE_EQ(priors[0].x_m, 10.0);
  EXPECT_DOUBLE_EQ(priors[0].sigma_y_m, 0.005);
  EXPECT_EQ(priors[0].source, "old.csv");
  EXPECT_EQ(priors[0].source_line, 2);
  EXPECT_EQ(priors[1].id, 2);
  EXPECT_EQ(priors[1].source_line, 3);
  ASSERT_EQ(notes.size(), 2U);
  EXPECT_NE(notes[0].find("old.csv:4: transponder 3 is ambiguous"), std::string::npos) << notes[0];
  EXPECT_NE(notes[1].find("old.csv:5: transponder 4 is unobservable"), std::string::npos)
      << notes[1];
}

TEST(PriorTable, RefusesMissingOrNonPositiveSigmasNamingLineAndField) {
  InputError missing =
      prior_error(std::string(kHeader) + "1,10.0,20.0,5.0,0.004,0.005,0.01,100,0,0.03,ok,,\n" +
                  "2,11.0,21.0,5.0,0.004,,0.01,100,0,0.03,ok,,\n");
  EXPECT_EQ(missing.file(), "old.csv");
  EXPECT_EQ(missing.line(), 3);
  EXPECT_EQ(missing.field(), "sigma_y_m");
  InputError negative =
      prior_error(std::string(kHeader) + "1,10.0,20.0,5.0,-0.004,0.005,0.01,100,0,0.03,ok,,\n");
  EXPECT_EQ(negative.line(), 2);
  EXPECT_EQ(negative.field(), "sigma_x_m");
  InputError empty_x =
      prior_error(std::string(kHeader) + "1,,,5.0,0.004,0.005,0.01,100,0,0.03,ok,,\n");
  EXPECT_EQ(empty_x.field(), "x_m");
  // Without sigma columns a table cannot give priors.
  InputError no_sigmas = prior_error("transponder,x_m,y_m,status\n1,10.0,20.0,ok\n");
  EXPECT_EQ(no_sigmas.line(), 1);
  EXPECT_NE(std::string(no_sigmas.what()).find("sigma_x_m"), std::string::npos) << no_sigmas.what();
}

// The survey of a site, and a short drive later.
struct Scenario {
  Simulation simulation;
  int new_id = 0;
  std::map<int, TruePosition> truth;
  Survey first;       // the site without the new transponder
  Drive short_drive;  // a stretch of the drive, the new transponder included
  Site short_site;    // no known coordinates: the priors fix the frame
  std::set<int> short_ids;
};

const Scenario& scenario() {
  static const Scenario built = [] {
    Scenario s;
    SimulationOptions options;
    options.kind = SiteKind::kHall;
    options.seed = 3;
    s.simulation = simulate(options);
    for (const TruePosition& p : s.simulation.truth) {
      s.truth[static_cast<int>(p.key)] = p;
    }
    // The new transponder: the highest id without known coordinates.
    for (const auto& [id, p] : s.truth) {
      const TransponderSpec* spec = s.simulation.site.find(id);
      if (spec == nullptr || (!spec->x_m && !spec->y_m)) {
        s.new_id = id;
      }
    }
    Drive without = s.simulation.drive;
    std::erase_if(without.ranges,
                  [&](const RangeMeasurement& r) { return r.transponder == s.new_id; });
    Site first_site = s.simulation.site;
    std::erase_if(first_site.transponders,
                  [&](const TransponderSpec& t) { return t.id == s.new_id; });
    s.first = solve(without, first_site, SolveOptions{});

    // A tenth of the drive, centred where the new transponder answers most.
    std::vector<std::int64_t> cycles;
    std::int64_t last_cycle = 0;
    for (const RangeMeasurement& r : s.simulation.drive.ranges) {
      if (r.transponder == s.new_id) {
        cycles.push_back(r.cycle);
      }
      last_cycle = std::max(last_cycle, r.cycle);
    }
    std::nth_element(cycles.begin(), cycles.begin() + cycles.size() / 2, cycles.end());
    const std::int64_t centre = cycles[cycles.size() / 2];
    const std::int64_t half = last_cycle / 20;
    s.short_drive = s.simulation.drive;
    s.short_drive.source = "short.csv";
    std::erase_if(s.short_drive.ranges, [&](const RangeMeasurement& r) {
      return r.cycle < centre - half || r.cycle > centre + half;
    });
    for (const RangeMeasurement& r : s.short_drive.ranges) {
      s.short_ids.insert(r.transponder);
    }
    s.short_site = s.simulation.site;
    s.short_site.source = "short.toml";
    std::erase_if(s.short_site.transponders,
                  [&](const TransponderSpec& t) { return s.short_ids.count(t.id) == 0; });
    for (TransponderSpec& t : s.short_site.transponders) {
      t.x_m.reset();
      t.y_m.reset();
    }
    return s;
  }();
  return built;
}

std::vector<TransponderPrior> priors_of(const Survey& survey) {
  std::vector<std::string> notes;
  return parse_prior_csv(format_table_csv(survey), "first.csv", &notes);
}

const TransponderResult* row_of(const Survey& survey, int id) {
  for (const TransponderResult& row : survey.transponders) {
    if (row.id == id) {
      return &row;
    }
  }
  return nullptr;
}

// How far a row of the table is from the simulated truth of its transponder.
double distance_to_truth(const TransponderResult& row, const std::map<int, TruePosition>& truth) {
  const TruePosition& p = truth.at(row.id);
  return std::hypot(row.x_m - p.x_m, row.y_m - p.y_m);
}

struct PriorsHeld {
  int old = 0;                     // transponders compared with their priors
  double worst_sigma_ratio = 0.0;  // reported sigma / inflation / prior sigma
  double worst_move = 0.0;         // in prior sigmas
};

// The old transponders (ok, with a prior and its sigmas; only those in
// `ranged` where given) against their priors: each within 4 prior sigmas of
// it, and, where `check_sigmas`, at least as certain as the prior alone (the
// covariance has the prior term in it), up to the solve's inflation of every
// sigma by its residuals. Rows with a sigma 0 were held exactly and are held
// again: nothing to compare.
PriorsHeld expect_held_by_priors(const Survey& survey, const Site& site,
                                 const std::set<int>* ranged, bool check_sigmas) {
  PriorsHeld held;
  const double inflation = std::sqrt(std::max(1.0, survey.summary.variance_factor));
  for (const TransponderPrior& prior : site.priors) {
    const TransponderResult* row = row_of(survey, prior.id);
    if (row == nullptr || row->status != TransponderStatus::kOk || !(prior.sigma_x_m > 0.0) ||
        !(prior.sigma_y_m > 0.0) || (ranged != nullptr && ranged->count(prior.id) == 0)) {
      continue;
    }
    ++held.old;
    EXPECT_LE(std::abs(row->x_m - prior.x_m), 4.0 * prior.sigma_x_m) << prior.id;
    EXPECT_LE(std::abs(row->y_m - prior.y_m), 4.0 * prior.sigma_y_m) << prior.id;
    held.worst_move = std::max({held.worst_move, std::abs(row->x_m - prior.x_m) / prior.sigma_x_m,
                                std::abs(row->y_m - prior.y_m) / prior.sigma_y_m});
    if (check_sigmas) {
      EXPECT_GT(row->sigma_x_m, 0.0) << prior.id;
      const double x_ratio = row->sigma_x_m / inflation / prior.sigma_x_m;
      const double y_ratio = row->sigma_y_m / inflation / prior.sigma_y_m;
      EXPECT_LE(x_ratio, 1.0001) << prior.id;
      EXPECT_LE(y_ratio, 1.0001) << prior.id;
      held.worst_sigma_ratio = std::max({held.worst_sigma_ratio, x_ratio, y_ratio});
    }
  }
  return held;
}

TEST(PriorSolve, ShortDriveLocatesTheNewTransponderAndKeepsTheOldOnesByTheirPriors) {
  const Scenario& s = scenario();
  ASSERT_TRUE(s.first.summary.usable()) << s.first.summary.one_line();
  ASSERT_EQ(row_of(s.first, s.new_id), nullptr);
  ASSERT_EQ(s.short_ids.count(s.new_id), 1U);
  ASSERT_LT(s.short_ids.size(), s.truth.size()) << "the short drive must leave some out";

  // Without priors the short site has no frame at all.
  EXPECT_THROW(solve(s.short_drive, s.short_site, SolveOptions{}), InputError);

  Site site = s.short_site;
  site.priors = priors_of(s.first);
  const Survey survey = solve(s.short_drive, site, SolveOptions{});
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();

  const TransponderResult* added = row_of(survey, s.new_id);
  ASSERT_NE(added, nullptr);
  const double error = distance_to_truth(*added, s.truth);
  std::printf(
      "short drive: %zu ranges, %d cycles, %zu transponders; new transponder %d: error "
      "%.4f m, radius95 %.4f m, status %s; variance factor %.2f\n",
      s.short_drive.ranges.size(), survey.summary.cycles_total, s.short_ids.size(), s.new_id, error,
      added->error_radius95_m, to_string(added->status), survey.summary.variance_factor);
  EXPECT_EQ(added->status, TransponderStatus::kOk);
  EXPECT_LE(error, site.tolerance_m);

  EXPECT_GE(expect_held_by_priors(survey, site, nullptr, true).old, 3);
}

TEST(PriorSolve, AssumedPriorSigmasSetTheReportedUncertainty) {
  // The same solve with all prior sigmas ten times larger: the old
  // transponders' sigmas must grow, so the prior is really in the covariance.
  const Scenario& s = scenario();
  Site tight = s.short_site;
  tight.priors = priors_of(s.first);
  Site loose = tight;
  for (TransponderPrior& prior : loose.priors) {
    prior.sigma_x_m *= 10.0;
    prior.sigma_y_m *= 10.0;
  }
  const Survey a = solve(s.short_drive, tight, SolveOptions{});
  const Survey b = solve(s.short_drive, loose, SolveOptions{});
  ASSERT_TRUE(a.summary.usable());
  ASSERT_TRUE(b.summary.usable());
  const TransponderResult* new_tight = row_of(a, s.new_id);
  const TransponderResult* new_loose = row_of(b, s.new_id);
  ASSERT_NE(new_tight, nullptr);
  ASSERT_NE(new_loose, nullptr);
  EXPECT_GT(new_loose->error_radius95_m, new_tight->error_radius95_m);
  int compared = 0;
  for (const TransponderPrior& prior : tight.priors) {
    const TransponderResult* old_tight = row_of(a, prior.id);
    const TransponderResult* old_loose = row_of(b, prior.id);
    if (old_tight == nullptr || old_loose == nullptr || !(prior.sigma_x_m > 0.0) ||
        old_tight->status != TransponderStatus::kOk) {
      continue;
    }
    ++compared;
    EXPECT_GT(old_loose->sigma_x_m, 1.5 * old_tight->sigma_x_m) << prior.id;
  }
  EXPECT_GE(compared, 3);
  std::printf("new transponder radius95: %.4f m with the table's sigmas, %.4f m with ten times\n",
              new_tight->error_radius95_m, new_loose->error_radius95_m);
}

TEST(PriorSolve, APriorFarOffTheRangesIsNamed) {
  const Scenario& s = scenario();
  Site site = s.short_site;
  site.priors = priors_of(s.first);
  // Move one old transponder's prior by 1 m, one the short drive sees.
  TransponderPrior* moved = nullptr;
  for (TransponderPrior& prior : site.priors) {
    if (s.short_ids.count(prior.id) != 0 && prior.sigma_x_m > 0.0 && prior.sigma_y_m > 0.0) {
      moved = &prior;
    }
  }
  ASSERT_NE(moved, nullptr);
  moved->x_m += 1.0;
  try {
    solve(s.short_drive, site, SolveOptions{});
    FAIL() << "a prior 1 m off the ranges was absorbed";
  } catch (const InputError& e) {
    std::printf("%s\n", e.what());
    EXPECT_EQ(e.file(), "first.csv");
    EXPECT_EQ(e.line(), moved->source_line);
    EXPECT_EQ(e.field(), "x_m");
    EXPECT_NE(std::string(e.what()).find("prior"), std::string::npos) << e.what();
  }
}

// An asynchronous drive (no cycle column) is solved in continuous time
// (continuous_trajectory.cc): its priors are unknowns with their residuals
// there too. The hall surveyed once without its new transponder, then a
// tenth of the drive (by time) around where that one answers, with the first
// table as priors and no known coordinates in the short site file.
struct ContinuousScenario {
  std::map<int, TruePosition> truth;
  int new_id = 0;
  Survey first;
  Drive short_drive;
  Site short_site;
  std::set<int> short_ids;
};

const ContinuousScenario& continuous_scenario() {
  static const ContinuousScenario built = [] {
    ContinuousScenario s;
    SimulationOptions options;
    options.kind = SiteKind::kHall;
    options.seed = 3;
    options.asynchronous = true;
    const Simulation simulation = simulate(options);
    for (const TruePosition& p : simulation.truth) {
      s.truth[static_cast<int>(p.key)] = p;
    }
    for (const auto& [id, p] : s.truth) {
      const TransponderSpec* spec = simulation.site.find(id);
      if (spec == nullptr || (!spec->x_m && !spec->y_m)) {
        s.new_id = id;
      }
    }
    Drive without = simulation.drive;
    std::erase_if(without.ranges,
                  [&](const RangeMeasurement& r) { return r.transponder == s.new_id; });
    Site first_site = simulation.site;
    std::erase_if(first_site.transponders,
                  [&](const TransponderSpec& t) { return t.id == s.new_id; });
    s.first = solve(without, first_site, SolveOptions{});

    std::vector<double> times;
    double last_time = 0.0;
    double first_time = simulation.drive.ranges.front().time_s;
    for (const RangeMeasurement& r : simulation.drive.ranges) {
      if (r.transponder == s.new_id) {
        times.push_back(r.time_s);
      }
      last_time = std::max(last_time, r.time_s);
      first_time = std::min(first_time, r.time_s);
    }
    std::nth_element(times.begin(), times.begin() + times.size() / 2, times.end());
    const double centre = times[times.size() / 2];
    const double half = (last_time - first_time) / 20.0;
    s.short_drive = simulation.drive;
    s.short_drive.source = "short.csv";
    std::erase_if(s.short_drive.ranges, [&](const RangeMeasurement& r) {
      return r.time_s < centre - half || r.time_s > centre + half;
    });
    for (const RangeMeasurement& r : s.short_drive.ranges) {
      s.short_ids.insert(r.transponder);
    }
    s.short_site = simulation.site;
    s.short_site.source = "short.toml";
    std::erase_if(s.short_site.transponders,
                  [&](const TransponderSpec& t) { return s.short_ids.count(t.id) == 0; });
    for (TransponderSpec& t : s.short_site.transponders) {
      t.x_m.reset();
      t.y_m.reset();
    }
    return s;
  }();
  return built;
}

TEST(ContinuousPrior, AnAsynchronousShortDriveLocatesTheNewTransponderWithThePriors) {
  const ContinuousScenario& s = continuous_scenario();
  ASSERT_TRUE(s.first.summary.usable()) << s.first.summary.one_line();
  ASSERT_FALSE(s.short_drive.has_cycle);
  ASSERT_EQ(s.short_ids.count(s.new_id), 1U);
  ASSERT_LT(s.short_ids.size(), s.truth.size()) << "the short drive must leave some out";
  // Without priors the short site has no frame, and no odometry gives one.
  EXPECT_THROW(solve(s.short_drive, s.short_site, SolveOptions{}), InputError);

  Site site = s.short_site;
  site.priors = priors_of(s.first);
  const Survey survey = solve(s.short_drive, site, SolveOptions{});
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  const TransponderResult* added = row_of(survey, s.new_id);
  ASSERT_NE(added, nullptr);
  const double error = distance_to_truth(*added, s.truth);
  std::printf(
      "asynchronous short drive: %zu ranges, %zu transponders; new transponder %d: error %.4f m, "
      "radius95 %.4f m, status %s; variance factor %.2f; %.2f s\n",
      s.short_drive.ranges.size(), s.short_ids.size(), s.new_id, error, added->error_radius95_m,
      to_string(added->status), survey.summary.variance_factor, survey.summary.total_seconds);
  EXPECT_EQ(added->status, TransponderStatus::kOk);
  EXPECT_LE(error, site.tolerance_m);

  const PriorsHeld held = expect_held_by_priors(survey, site, &s.short_ids, true);
  std::printf(
      "%d old transponders with priors: largest sigma / inflation / prior sigma %.3f, largest "
      "move %.2f prior sigmas\n",
      held.old, held.worst_sigma_ratio, held.worst_move);
  EXPECT_GE(held.old, 3);
}

TEST(ContinuousPrior, AnotherVehiclesRangeOffsetIsEstimatedWithThePriors) {
  // The short drive by another vehicle: its cables add 0.2 m to every range.
  const ContinuousScenario& s = continuous_scenario();
  ASSERT_TRUE(s.first.summary.usable()) << s.first.summary.one_line();
  Drive drive = s.short_drive;
  for (RangeMeasurement& r : drive.ranges) {
    r.range_m += 0.2;
  }
  Site site = s.short_site;
  site.priors = priors_of(s.first);
  site.range_offset = RangeOffsetModel::kGlobal;
  const Survey survey = solve(drive, site, SolveOptions{});
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  ASSERT_EQ(survey.range_calibration.size(), 1U);
  const RangeCalibrationResult& offset = survey.range_calibration.front();
  const TransponderResult* added = row_of(survey, s.new_id);
  ASSERT_NE(added, nullptr);
  const double error = distance_to_truth(*added, s.truth);
  std::printf(
      "range offset %.4f +- %.4f m (truth 0.2); new transponder %d: error %.4f m, "
      "radius95 %.4f m, status %s\n",
      offset.value, offset.sigma, s.new_id, error, added->error_radius95_m,
      to_string(added->status));
  EXPECT_GT(offset.sigma, 0.0);
  EXPECT_LE(std::abs(offset.value - 0.2), 3.0 * offset.sigma);
  EXPECT_EQ(added->status, TransponderStatus::kOk);
  EXPECT_LE(error, site.tolerance_m);
}

TEST(ContinuousPrior, AShortDriveWithOdometryIsPutIntoThePriorsFrame) {
  // The per-cycle short drive of the hall with the vehicle's odometry (here
  // the simulated path's own steps): solved in continuous time, dead
  // reckoning from its own origin, moved onto the priors' frame.
  const Scenario& s = scenario();
  ASSERT_TRUE(s.first.summary.usable()) << s.first.summary.one_line();
  double begin = s.short_drive.ranges.front().time_s;
  double end = begin;
  for (const RangeMeasurement& r : s.short_drive.ranges) {
    begin = std::min(begin, r.time_s);
    end = std::max(end, r.time_s);
  }
  Odometry odometry;
  odometry.source = "odometry.csv";
  double previous_direction = 0.0;
  const std::vector<TruePosition>& path = s.simulation.truth_trajectory;
  for (std::size_t i = 0; i < path.size(); ++i) {
    if (path[i].time_s < begin - 1.0 || path[i].time_s > end + 1.0) {
      continue;
    }
    OdometryStep step;
    step.time_s = path[i].time_s;
    if (!odometry.steps.empty()) {
      const TruePosition& q = path[i - 1];
      step.distance_m = std::hypot(path[i].x_m - q.x_m, path[i].y_m - q.y_m);
      const double direction = step.distance_m > 1e-6
                                   ? std::atan2(path[i].y_m - q.y_m, path[i].x_m - q.x_m)
                                   : previous_direction;
      step.heading_change_rad =
          odometry.steps.size() > 1
              ? std::remainder(direction - previous_direction, 2.0 * std::acos(-1.0))
              : 0.0;
      previous_direction = direction;
    }
    odometry.steps.push_back(step);
  }
  Site site = s.short_site;
  site.priors = priors_of(s.first);
  const Survey survey = solve(s.short_drive, site, &odometry, SolveOptions{});
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  EXPECT_EQ(survey.summary.objective, "range, continuous time");
  EXPECT_TRUE(survey.free_frame.empty()) << survey.free_frame;
  const TransponderResult* added = row_of(survey, s.new_id);
  ASSERT_NE(added, nullptr);
  const double error = distance_to_truth(*added, s.truth);
  std::printf(
      "with odometry (%zu steps): new transponder %d: error %.4f m, radius95 %.4f m, "
      "status %s; %.2f s\n",
      odometry.steps.size(), s.new_id, error, added->error_radius95_m, to_string(added->status),
      survey.summary.total_seconds);
  EXPECT_EQ(added->status, TransponderStatus::kOk);
  EXPECT_LE(error, site.tolerance_m);
  EXPECT_GE(expect_held_by_priors(survey, site, &s.short_ids, false).old, 3);
}

TEST(ContinuousPrior, APriorFarOffTheRangesIsNamed) {
  const ContinuousScenario& s = continuous_scenario();
  ASSERT_TRUE(s.first.summary.usable()) << s.first.summary.one_line();
  Site site = s.short_site;
  site.priors = priors_of(s.first);
  TransponderPrior* moved = nullptr;
  for (TransponderPrior& prior : site.priors) {
    if (s.short_ids.count(prior.id) != 0 && prior.sigma_x_m > 0.0 && prior.sigma_y_m > 0.0) {
      moved = &prior;
    }
  }
  ASSERT_NE(moved, nullptr);
  moved->x_m += 1.0;
  try {
    const Survey survey = solve(s.short_drive, site, SolveOptions{});
    FAIL() << "a prior 1 m off the ranges was absorbed: " << survey.summary.one_line();
  } catch (const InputError& e) {
    std::printf("%s\n", e.what());
    EXPECT_EQ(e.file(), "first.csv");
    EXPECT_EQ(e.line(), moved->source_line);
    EXPECT_EQ(e.field(), "x_m");
    EXPECT_NE(std::string(e.what()).find("prior"), std::string::npos) << e.what();
  }
}

// A site with a range offset (cable delays) or scale to estimate, surveyed
// once without two transponders, then extended by a short drive with the
// first table as priors: the joint calibration estimate takes the priors with
// their sigmas (range_calibration.cc).
struct CalibratedScenario {
  std::map<int, TruePosition> truth;
  std::vector<int> new_ids;
  Survey first;
  Drive short_drive;
  Site short_site;
  std::set<int> short_ids;
};

CalibratedScenario calibrated_scenario(double offset_m, double scale) {
  CalibratedScenario s;
  SimulationOptions options;
  options.kind = SiteKind::kHall;
  options.seed = 3;
  options.range_offset_m = offset_m;
  options.range_scale = scale;
  const Simulation simulation = simulate(options);
  for (const TruePosition& p : simulation.truth) {
    s.truth[static_cast<int>(p.key)] = p;
  }
  // The new transponders: the two highest ids without known coordinates.
  for (auto it = s.truth.rbegin(); it != s.truth.rend() && s.new_ids.size() < 2; ++it) {
    const TransponderSpec* spec = simulation.site.find(it->first);
    if (spec == nullptr || (!spec->x_m && !spec->y_m)) {
      s.new_ids.push_back(it->first);
    }
  }
  const auto is_new = [&](int id) {
    return std::find(s.new_ids.begin(), s.new_ids.end(), id) != s.new_ids.end();
  };
  Site site = simulation.site;
  site.range_offset = offset_m != 0.0 ? RangeOffsetModel::kGlobal : RangeOffsetModel::kNone;
  site.range_scale = scale != 1.0;
  Drive without = simulation.drive;
  std::erase_if(without.ranges, [&](const RangeMeasurement& r) { return is_new(r.transponder); });
  Site first_site = site;
  std::erase_if(first_site.transponders, [&](const TransponderSpec& t) { return is_new(t.id); });
  s.first = solve(without, first_site, SolveOptions{});

  // A tenth of the drive, centred where the new transponders answer most.
  std::vector<std::int64_t> cycles;
  std::int64_t last_cycle = 0;
  for (const RangeMeasurement& r : simulation.drive.ranges) {
    if (is_new(r.transponder)) {
      cycles.push_back(r.cycle);
    }
    last_cycle = std::max(last_cycle, r.cycle);
  }
  std::nth_element(cycles.begin(), cycles.begin() + cycles.size() / 2, cycles.end());
  const std::int64_t centre = cycles[cycles.size() / 2];
  const std::int64_t half = last_cycle / 20;
  s.short_drive = simulation.drive;
  s.short_drive.source = "short.csv";
  std::erase_if(s.short_drive.ranges, [&](const RangeMeasurement& r) {
    return r.cycle < centre - half || r.cycle > centre + half;
  });
  for (const RangeMeasurement& r : s.short_drive.ranges) {
    s.short_ids.insert(r.transponder);
  }
  s.short_site = site;
  s.short_site.source = "short.toml";
  std::erase_if(s.short_site.transponders,
                [&](const TransponderSpec& t) { return s.short_ids.count(t.id) == 0; });
  for (TransponderSpec& t : s.short_site.transponders) {
    t.x_m.reset();
    t.y_m.reset();
  }
  return s;
}

const CalibratedScenario& offset_scenario() {
  static const CalibratedScenario built = calibrated_scenario(0.2, 1.0);
  return built;
}

const CalibratedScenario& scale_scenario() {
  static const CalibratedScenario built = calibrated_scenario(0.0, 1.002);
  return built;
}

const RangeCalibrationResult* calibration_of(const Survey& survey, const std::string& name) {
  for (const RangeCalibrationResult& r : survey.range_calibration) {
    if (r.name == name) {
      return &r;
    }
  }
  return nullptr;
}

void expect_extended_with_calibration(const CalibratedScenario& s, const std::string& name,
                                      double truth) {
  ASSERT_TRUE(s.first.summary.usable()) << s.first.summary.one_line();
  for (int id : s.new_ids) {
    ASSERT_EQ(s.short_ids.count(id), 1U) << "the short drive must range new transponder " << id;
  }
  ASSERT_LT(s.short_ids.size(), s.truth.size()) << "the short drive must leave some out";
  Site site = s.short_site;
  site.priors = priors_of(s.first);
  const Survey survey = solve(s.short_drive, site, SolveOptions{});
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  ASSERT_EQ(survey.summary.termination, TerminationType::kConvergence);

  const RangeCalibrationResult* estimated = calibration_of(survey, name);
  ASSERT_NE(estimated, nullptr) << survey.summary.calibration;
  std::printf("%s: %.6f +- %.6f (truth %.6f); first survey: %s\n", name.c_str(), estimated->value,
              estimated->sigma, truth, s.first.summary.calibration.c_str());
  EXPECT_GT(estimated->sigma, 0.0);
  EXPECT_LE(std::abs(estimated->value - truth), 3.0 * estimated->sigma);

  for (int id : s.new_ids) {
    const TransponderResult* added = row_of(survey, id);
    ASSERT_NE(added, nullptr) << id;
    const double error = distance_to_truth(*added, s.truth);
    std::printf("new transponder %d: error %.4f m, radius95 %.4f m, status %s\n", id, error,
                added->error_radius95_m, to_string(added->status));
    EXPECT_EQ(added->status, TransponderStatus::kOk) << id;
    EXPECT_LE(error, site.tolerance_m) << id;
  }

  // The priors are in the joint covariance: an old transponder is reported no
  // less certain than its table said (without the new drive), and consistent
  // with it.
  const PriorsHeld held = expect_held_by_priors(survey, site, &s.short_ids, true);
  std::printf(
      "%d old transponders with priors; largest sigma / inflation / prior sigma %.3f; variance "
      "factor %.2f; %.2f s\n",
      held.old, held.worst_sigma_ratio, survey.summary.variance_factor,
      survey.summary.total_seconds);
  EXPECT_GE(held.old, 3);
}

TEST(PriorCalibration, ARangeOffsetIsEstimatedWithThePriorsOfAnEarlierSurvey) {
  expect_extended_with_calibration(offset_scenario(), "range offset", 0.2);
}

TEST(PriorCalibration, ARangeScaleIsEstimatedWithThePriorsOfAnEarlierSurvey) {
  expect_extended_with_calibration(scale_scenario(), "range scale", 1.002);
}

TEST(PriorCalibration, APriorFarOffTheRangesIsNamedWithARangeOffsetToEstimate) {
  const CalibratedScenario& s = offset_scenario();
  ASSERT_TRUE(s.first.summary.usable()) << s.first.summary.one_line();
  Site site = s.short_site;
  site.priors = priors_of(s.first);
  TransponderPrior* moved = nullptr;
  for (TransponderPrior& prior : site.priors) {
    if (s.short_ids.count(prior.id) != 0 && prior.sigma_x_m > 0.0 && prior.sigma_y_m > 0.0) {
      moved = &prior;
    }
  }
  ASSERT_NE(moved, nullptr);
  moved->x_m += 1.0;
  try {
    const Survey survey = solve(s.short_drive, site, SolveOptions{});
    FAIL() << "a prior 1 m off the ranges was absorbed: " << survey.summary.one_line();
  } catch (const InputError& e) {
    std::printf("%s\n", e.what());
    EXPECT_EQ(e.file(), "first.csv");
    EXPECT_EQ(e.line(), moved->source_line);
    EXPECT_EQ(e.field(), "x_m");
    EXPECT_NE(std::string(e.what()).find("prior"), std::string::npos) << e.what();
  }
}

std::string read_text(const std::filesystem::path& path) {
  std::ifstream in(path);
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

void write_text(const std::filesystem::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::trunc);
  out << text;
}

// `lprcal solve --prior` end to end; returns the exit status.
int run_solve(const std::filesystem::path& dir, const std::string& prior) {
  const std::string command = std::string(LPRCAL_BIN_DIR "/lprcal") + " solve --quiet --drive " +
                              (dir / "short.csv").string() + " --site " +
                              (dir / "short.toml").string() + " --out " +
                              (dir / "table.csv").string() + " --prior " + prior + " >" +
                              (dir / "out.txt").string() + " 2>" + (dir / "err.txt").string();
  const int status = std::system(command.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

TEST(PriorCli, SolvesWithAPriorTableAndRefusesABadOneNamingItsLine) {
  const Scenario& s = scenario();
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("lprcal_prior_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  write_text(dir / "short.csv", format_drive_csv(s.short_drive));
  write_text(dir / "short.toml", format_site_toml(s.short_site));
  const std::string table = format_table_csv(s.first);
  write_text(dir / "first.csv", table);

  ASSERT_EQ(run_solve(dir, (dir / "first.csv").string()), 0) << read_text(dir / "err.txt");
  const std::vector<TransponderResult> rows = read_table_csv((dir / "table.csv").string());
  bool found = false;
  for (const TransponderResult& row : rows) {
    if (row.id == s.new_id) {
      found = true;
      EXPECT_EQ(row.status, TransponderStatus::kOk);
      const TruePosition& truth = s.truth.at(s.new_id);
      EXPECT_LE(std::hypot(row.x_m - truth.x_m, row.y_m - truth.y_m), s.short_site.tolerance_m);
    }
  }
  EXPECT_TRUE(found);
  // The old transponders the short drive did not range are said to be unused.
  EXPECT_NE(read_text(dir / "out.txt").find("is not in the drive: its prior is unused"),
            std::string::npos)
      << read_text(dir / "out.txt");

  // A negative sigma_x_m (the fifth field) on the first row that has one > 0.
  std::istringstream lines(table);
  std::string line;
  std::string bad;
  int bad_line = 0;
  for (int n = 1; std::getline(lines, line); ++n) {
    std::size_t sigma_x = 0;
    for (int comma = 0; comma < 4; ++comma) {
      sigma_x = line.find(',', sigma_x) + 1;
    }
    if (n > 1 && bad_line == 0 && std::atof(line.c_str() + sigma_x) > 0.0) {
      line.insert(sigma_x, "-");
      bad_line = n;
    }
    bad += line + "\n";
  }
  ASSERT_GT(bad_line, 0);
  write_text(dir / "bad.csv", bad);
  EXPECT_EQ(run_solve(dir, (dir / "bad.csv").string()), 2);
  const std::string err = read_text(dir / "err.txt");
  EXPECT_NE(err.find("bad.csv:" + std::to_string(bad_line) + ": field 'sigma_x_m'"),
            std::string::npos)
      << err;
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace lprcal
