// The Survey as JSON: a lossless round trip of what the solver produces and
// of every corner value, and errors that name the bad field.

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <functional>
#include <limits>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>

#include "lprcal/simulate.h"
#include "lprcal/solve.h"
#include "survey_json.h"

namespace lprcal {
namespace {

using Json = nlohmann::ordered_json;

// The same bits, or both NaN (JSON null carries no payload).
bool Same(double a, double b) {
  return (std::isnan(a) && std::isnan(b)) || std::memcmp(&a, &b, sizeof a) == 0;
}

#define EXPECT_SAME(a, b) EXPECT_TRUE(Same(a, b)) << #a << " = " << (a) << " vs " << (b)

void ExpectSameSurvey(const Survey& actual, const Survey& expected) {
  ASSERT_EQ(actual.transponders.size(), expected.transponders.size());
  for (std::size_t i = 0; i < actual.transponders.size(); ++i) {
    SCOPED_TRACE("transponders[" + std::to_string(i) + "]");
    const TransponderResult& a = actual.transponders[i];
    const TransponderResult& e = expected.transponders[i];
    EXPECT_EQ(a.id, e.id);
    EXPECT_SAME(a.x_m, e.x_m);
    EXPECT_SAME(a.y_m, e.y_m);
    EXPECT_SAME(a.z_m, e.z_m);
    EXPECT_SAME(a.sigma_x_m, e.sigma_x_m);
    EXPECT_SAME(a.sigma_y_m, e.sigma_y_m);
    EXPECT_SAME(a.cov_xy_m2, e.cov_xy_m2);
    EXPECT_SAME(a.error_radius95_m, e.error_radius95_m);
    EXPECT_EQ(a.ranges_used, e.ranges_used);
    EXPECT_EQ(a.ranges_rejected, e.ranges_rejected);
    EXPECT_SAME(a.rms_residual_m, e.rms_residual_m);
    EXPECT_EQ(a.status, e.status);
  }
  ASSERT_EQ(actual.trajectory.size(), expected.trajectory.size());
  for (std::size_t i = 0; i < actual.trajectory.size(); ++i) {
    SCOPED_TRACE("trajectory[" + std::to_string(i) + "]");
    const PositionResult& a = actual.trajectory[i];
    const PositionResult& e = expected.trajectory[i];
    EXPECT_EQ(a.cycle, e.cycle);
    EXPECT_SAME(a.time_s, e.time_s);
    EXPECT_SAME(a.x_m, e.x_m);
    EXPECT_SAME(a.y_m, e.y_m);
    EXPECT_EQ(a.located, e.located);
  }
  ASSERT_EQ(actual.ranges.size(), expected.ranges.size());
  for (std::size_t i = 0; i < actual.ranges.size(); ++i) {
    SCOPED_TRACE("ranges[" + std::to_string(i) + "]");
    const RangeResult& a = actual.ranges[i];
    const RangeResult& e = expected.ranges[i];
    EXPECT_EQ(a.drive_index, e.drive_index);
    EXPECT_EQ(a.cycle, e.cycle);
    EXPECT_EQ(a.transponder, e.transponder);
    EXPECT_SAME(a.residual_m, e.residual_m);
    EXPECT_EQ(a.use, e.use);
  }
  const Summary& a = actual.summary;
  const Summary& e = expected.summary;
  EXPECT_EQ(a.termination, e.termination);
  EXPECT_EQ(a.message, e.message);
  EXPECT_EQ(a.objective, e.objective);
  EXPECT_EQ(a.linear_solver, e.linear_solver);
  EXPECT_EQ(a.iterations, e.iterations);
  EXPECT_EQ(a.attempts, e.attempts);
  EXPECT_SAME(a.initial_cost, e.initial_cost);
  EXPECT_SAME(a.final_cost, e.final_cost);
  EXPECT_SAME(a.start_seconds, e.start_seconds);
  EXPECT_SAME(a.refine_seconds, e.refine_seconds);
  EXPECT_SAME(a.total_seconds, e.total_seconds);
  EXPECT_EQ(a.ranges_total, e.ranges_total);
  EXPECT_EQ(a.ranges_used, e.ranges_used);
  EXPECT_EQ(a.ranges_rejected, e.ranges_rejected);
  EXPECT_EQ(a.cycles_located, e.cycles_located);
  EXPECT_EQ(a.cycles_total, e.cycles_total);
  EXPECT_EQ(a.transponders_known, e.transponders_known);
  EXPECT_EQ(a.transponders_ok, e.transponders_ok);
  EXPECT_EQ(a.transponders_poor, e.transponders_poor);
  EXPECT_EQ(a.transponders_unobservable, e.transponders_unobservable);
  EXPECT_SAME(a.residual_rms_m, e.residual_rms_m);
  EXPECT_SAME(a.variance_factor, e.variance_factor);
  EXPECT_SAME(a.unexplained_cycle_share, e.unexplained_cycle_share);
  EXPECT_EQ(a.ranges_multipath, e.ranges_multipath);
  EXPECT_EQ(a.calibration, e.calibration);
  EXPECT_EQ(a.one_line(), e.one_line());
}

TEST(SurveyJson, RangeCalibrationRoundTrips) {
  Survey survey;
  survey.summary.ranges_multipath = 12;
  survey.summary.calibration = "range offset +0.2000 +- 0.0010 m (all transponders)";
  survey.range_calibration.push_back({"range offset", "all transponders", 0.2, 0.001, "m"});
  survey.range_calibration.push_back({"range scale", "all transponders", 1.002, 4e-5, ""});
  const Survey back = survey_from_json(survey_to_json(survey));
  EXPECT_EQ(back.summary.ranges_multipath, 12);
  EXPECT_EQ(back.summary.calibration, survey.summary.calibration);
  ASSERT_EQ(back.range_calibration.size(), 2u);
  EXPECT_EQ(back.range_calibration[1].name, "range scale");
  EXPECT_EQ(back.range_calibration[1].unit, "");
  EXPECT_DOUBLE_EQ(back.range_calibration[0].value, 0.2);
  EXPECT_DOUBLE_EQ(back.range_calibration[1].sigma, 4e-5);
  // A survey stored before these fields existed still reads, without them.
  Json old = Json::parse(survey_to_json(survey));
  old.erase("range_calibration");
  old["summary"].erase("ranges_multipath");
  old["summary"].erase("calibration");
  const Survey older = survey_from_json(old.dump());
  EXPECT_TRUE(older.range_calibration.empty());
  EXPECT_EQ(older.summary.ranges_multipath, 0);
}

TEST(SurveyJson, RoundTripOfASolvedSite) {
  SimulationOptions options;
  options.kind = SiteKind::kSeed;  // 20 transponders, 540 cycles: a second to solve
  options.seed = 2;
  const Simulation simulation = simulate(options);
  SolveOptions solve_options;
  solve_options.threads = 2;
  const Survey survey = solve(simulation.drive, simulation.site, solve_options);
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  ASSERT_FALSE(survey.transponders.empty());
  ASSERT_FALSE(survey.trajectory.empty());
  ASSERT_EQ(survey.ranges.size(), simulation.drive.ranges.size());

  const std::string text = survey_to_json(survey);
  const Survey back = survey_from_json(text);
  ExpectSameSurvey(back, survey);
  EXPECT_EQ(survey_to_json(back), text) << "a second round trip changes the text";

  // The layout a client reads.
  const Json json = Json::parse(text);
  EXPECT_EQ(json["format_version"], 2);
  EXPECT_EQ(json["transponders"].size(), survey.transponders.size());
  // Per-range results by column, each column as long as the drive.
  for (const char* column : {"drive_index", "cycle", "transponder", "residual_m", "use"}) {
    EXPECT_EQ(json["ranges"][column].size(), survey.ranges.size()) << column;
  }
  EXPECT_EQ(json["ranges"]["use"][0], to_string(survey.ranges[0].use));
  EXPECT_EQ(json["transponders"][0]["status"], to_string(survey.transponders[0].status));
  EXPECT_EQ(json["summary"]["termination"], "converged");
  EXPECT_EQ(json["summary"]["ranges_total"], survey.summary.ranges_total);
}

Survey CornerSurvey() {
  Survey survey;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  TransponderResult known;
  known.id = 1;
  known.x_m = -0.0;
  known.y_m = 0.0;
  known.z_m = 11.2;
  known.sigma_x_m = 0.0;
  known.sigma_y_m = std::numeric_limits<double>::denorm_min();
  known.cov_xy_m2 = -std::numeric_limits<double>::max();
  known.error_radius95_m = 0.1 + 0.2;
  known.ranges_used = std::numeric_limits<int>::max();
  known.ranges_rejected = 0;
  known.rms_residual_m = 1e-300;
  known.status = TransponderStatus::kKnown;
  survey.transponders.push_back(known);
  TransponderResult ok = known;
  ok.id = std::numeric_limits<int>::max();
  ok.x_m = 123456.789012345678;
  ok.status = TransponderStatus::kOk;
  survey.transponders.push_back(ok);
  TransponderResult poor = known;
  poor.id = std::numeric_limits<int>::min();
  poor.error_radius95_m = inf;
  poor.cov_xy_m2 = -inf;
  poor.status = TransponderStatus::kPoor;
  survey.transponders.push_back(poor);
  TransponderResult unobservable;  // every position field NaN
  unobservable.id = 0;
  unobservable.ranges_used = 2;
  unobservable.ranges_rejected = -1;
  survey.transponders.push_back(unobservable);

  survey.trajectory.push_back({std::numeric_limits<std::int64_t>::min(), nan, 1.0, 2.0, true});
  survey.trajectory.push_back({std::numeric_limits<std::int64_t>::max(), 0.25, nan, nan, false});
  survey.trajectory.push_back({0, -0.0, 1e308, -1e-308, true});

  survey.ranges.push_back(
      {0, std::numeric_limits<std::int64_t>::min(), 0, 0.0123, RangeUse::kUsed});
  survey.ranges.push_back({std::numeric_limits<int>::max(),
                           std::numeric_limits<std::int64_t>::max(),
                           std::numeric_limits<int>::max(), inf, RangeUse::kOutlier});
  survey.ranges.push_back({7, -3, std::numeric_limits<int>::min(), nan, RangeUse::kUnitError});
  survey.ranges.push_back({8, 0, 4, -0.0, RangeUse::kNotLocated});
  survey.ranges.push_back({9, 1, 4, -inf, RangeUse::kOutlier});

  Summary& s = survey.summary;
  s.termination = TerminationType::kNoConvergence;
  s.message = "iteration limit \"200\" reached\n\tsecond line, ümlaut, \xe2\x82\xac";
  s.objective = "seed";
  s.linear_solver = "cholmod";
  s.iterations = 200;
  s.attempts = 3;
  s.initial_cost = inf;
  s.final_cost = nan;
  s.start_seconds = 1.0 / 3.0;
  s.refine_seconds = 2.0 / 3.0;
  s.total_seconds = 1.0;
  s.ranges_total = 1;
  s.ranges_used = 2;
  s.ranges_rejected = 3;
  s.cycles_located = 4;
  s.cycles_total = 5;
  s.transponders_known = 6;
  s.transponders_ok = 7;
  s.transponders_poor = 8;
  s.transponders_unobservable = 9;
  s.residual_rms_m = 0.03;
  s.variance_factor = 1.0000000000000002;
  s.unexplained_cycle_share = 0.0;
  return survey;
}

TEST(SurveyJson, CornerValuesRoundTripBitForBit) {
  const Survey survey = CornerSurvey();
  const std::string text = survey_to_json(survey);
  ExpectSameSurvey(survey_from_json(text), survey);

  const Json json = Json::parse(text);
  EXPECT_TRUE(json["transponders"][3]["x_m"].is_null()) << "NaN is null";
  EXPECT_TRUE(json["summary"]["final_cost"].is_null());
  EXPECT_EQ(json["transponders"][2]["error_radius95_m"], "inf");
  EXPECT_EQ(json["transponders"][2]["cov_xy_m2"], "-inf");
  EXPECT_EQ(json["transponders"][3]["status"], "unobservable");
  EXPECT_EQ(json["summary"]["termination"], "no_convergence");
  EXPECT_TRUE(json["ranges"]["residual_m"][2].is_null());
  EXPECT_EQ(json["ranges"]["residual_m"][1], "inf");
  EXPECT_EQ(json["ranges"]["use"][2], "unit_error");
  EXPECT_EQ(json["ranges"]["use"][3], "not_located");
  EXPECT_EQ(text.find('\n'), std::string::npos) << "one line, newlines in strings escaped";

  Survey empty;
  ExpectSameSurvey(survey_from_json(survey_to_json(empty)), empty);
  for (const TerminationType type : {TerminationType::kConvergence, TerminationType::kNoConvergence,
                                     TerminationType::kFailure}) {
    Survey one;
    one.summary.termination = type;
    EXPECT_EQ(survey_from_json(survey_to_json(one)).summary.termination, type);
  }
}

TEST(SurveyJson, IntegersAreAcceptedWhereANumberIsExpected) {
  Json json = Json::parse(survey_to_json(CornerSurvey()));
  json["transponders"][0]["x_m"] = 12;
  json["summary"]["final_cost"] = -3;
  const Survey survey = survey_from_json(json.dump());
  EXPECT_EQ(survey.transponders[0].x_m, 12.0);
  EXPECT_EQ(survey.summary.final_cost, -3.0);
}

// Applies `edit` to a valid survey's JSON and expects survey_from_json to
// fail with exactly `message`.
void ExpectBadField(const std::function<void(Json&)>& edit, const std::string& message) {
  Json json = Json::parse(survey_to_json(CornerSurvey()));
  edit(json);
  try {
    survey_from_json(json.dump());
  } catch (const std::invalid_argument& error) {
    EXPECT_EQ(std::string(error.what()), message);
    return;
  }
  ADD_FAILURE() << "accepted, expected: " << message;
}

TEST(SurveyJson, BadFieldsAreNamedByTheirPath) {
  ExpectBadField([](Json& j) { j["transponders"][3]["status"] = "maybe"; },
                 "transponders[3].status: unknown status 'maybe' (known: known, ok, poor, "
                 "unobservable, ambiguous, conflicting)");
  ExpectBadField([](Json& j) { j["summary"]["termination"] = "done"; },
                 "summary.termination: unknown termination 'done' (known: converged, "
                 "no_convergence, failure)");
  ExpectBadField([](Json& j) { j["transponders"][0]["id"] = 1.5; },
                 "transponders[0].id: expected an integer, got 1.5");
  ExpectBadField([](Json& j) { j["transponders"][1]["id"] = 2147483648LL; },
                 "transponders[1].id: out of range, got 2147483648");
  ExpectBadField([](Json& j) { j["transponders"][1]["ranges_used"] = -2147483649LL; },
                 "transponders[1].ranges_used: out of range, got -2147483649");
  ExpectBadField([](Json& j) { j["trajectory"][0]["cycle"] = 9223372036854775808ULL; },
                 "trajectory[0].cycle: out of range, got 9223372036854775808");
  ExpectBadField([](Json& j) { j["trajectory"][1]["located"] = 1; },
                 "trajectory[1].located: expected true or false, got 1");
  ExpectBadField([](Json& j) { j["transponders"][2]["x_m"] = "12.5"; },
                 "transponders[2].x_m: expected a number, null, \"inf\" or \"-inf\", got the "
                 "string '12.5'");
  ExpectBadField([](Json& j) { j["transponders"][2]["x_m"] = true; },
                 "transponders[2].x_m: expected a number, null, \"inf\" or \"-inf\", got true");
  ExpectBadField([](Json& j) { j["summary"]["message"] = nullptr; },
                 "summary.message: expected a string, got null");
  ExpectBadField([](Json& j) { j["summary"].erase("iterations"); }, "summary.iterations: missing");
  ExpectBadField([](Json& j) { j["summary"]["iteration"] = 3; },
                 "summary.iteration: unknown field");
  ExpectBadField([](Json& j) { j["trajectory"][2]["z_m"] = 0; },
                 "trajectory[2].z_m: unknown field");
  ExpectBadField([](Json& j) { j["transponders"][1] = 5; },
                 "transponders[1]: expected an object, got 5");
  ExpectBadField([](Json& j) { j["transponders"] = Json::object(); },
                 "transponders: expected an array, got an object");
  ExpectBadField([](Json& j) { j["summary"] = Json::array(); },
                 "summary: expected an object, got an array");
  ExpectBadField([](Json& j) { j.erase("trajectory"); }, "trajectory: missing");
  ExpectBadField([](Json& j) { j["extra"] = 1; }, "extra: unknown field");
  ExpectBadField([](Json& j) { j["format_version"] = 3; },
                 "format_version: unsupported version 3 (this program reads 1 to 2)");
  ExpectBadField([](Json& j) { j["format_version"] = 0; },
                 "format_version: unsupported version 0 (this program reads 1 to 2)");
  ExpectBadField([](Json& j) { j["ranges"]["use"][1] = "maybe"; },
                 "ranges.use[1]: unknown range use 'maybe' (known: used, unit_error, outlier, "
                 "not_located, multipath)");
  ExpectBadField([](Json& j) { j["ranges"]["use"][0] = 3; },
                 "ranges.use[0]: expected a string, got 3");
  ExpectBadField([](Json& j) { j["ranges"]["drive_index"][2] = -1; },
                 "ranges.drive_index[2]: out of range, got -1");
  ExpectBadField([](Json& j) { j["ranges"]["transponder"][4] = 2147483648LL; },
                 "ranges.transponder[4]: out of range, got 2147483648");
  ExpectBadField([](Json& j) { j["ranges"]["cycle"][3] = 0.5; },
                 "ranges.cycle[3]: expected an integer, got 0.5");
  ExpectBadField([](Json& j) { j["ranges"]["residual_m"][0] = "0.1"; },
                 "ranges.residual_m[0]: expected a number, null, \"inf\" or \"-inf\", got the "
                 "string '0.1'");
  ExpectBadField([](Json& j) { j["ranges"]["cycle"].erase(0); },
                 "ranges.cycle: has 4 entries, drive_index has 5");
  ExpectBadField([](Json& j) { j["ranges"]["residual"] = Json::array(); },
                 "ranges.residual: unknown field");
  ExpectBadField([](Json& j) { j["ranges"].erase("use"); }, "ranges.use: missing");
  ExpectBadField([](Json& j) { j["ranges"] = Json::array(); },
                 "ranges: expected an object, got an array");
  ExpectBadField([](Json& j) { j.erase("ranges"); }, "ranges: missing");
  // Version 1, stored before the per-range results, has no "ranges".
  ExpectBadField([](Json& j) { j["format_version"] = 1; }, "ranges: unknown field");
  ExpectBadField([](Json& j) { j = Json::array(); }, "survey: expected an object, got an array");
}

TEST(SurveyJson, Version1SurveysStillReadWithoutRanges) {
  Json json = Json::parse(survey_to_json(CornerSurvey()));
  json["format_version"] = 1;
  json.erase("ranges");
  const Survey survey = survey_from_json(json.dump());
  EXPECT_TRUE(survey.ranges.empty());
  Survey expected = CornerSurvey();
  expected.ranges.clear();
  ExpectSameSurvey(survey, expected);
}

TEST(SurveyJson, TextThatIsNotJsonIsRefused) {
  try {
    survey_from_json("{\"transponders\": [1, 2,");
    ADD_FAILURE() << "accepted";
  } catch (const std::invalid_argument& error) {
    const std::string message = error.what();
    EXPECT_EQ(message.rfind("survey: parse error at line 1, column ", 0), 0U) << message;
    EXPECT_EQ(message.find("[json.exception"), std::string::npos) << message;
  }
  EXPECT_THROW(survey_from_json(""), std::invalid_argument);
  EXPECT_THROW(survey_from_json("{\"x_m\": NaN}"), std::invalid_argument);
  // A number no double holds: the parser throws out_of_range, not parse_error.
  try {
    survey_from_json("{\"format_version\": 1e999}");
    ADD_FAILURE() << "accepted";
  } catch (const std::invalid_argument& error) {
    const std::string message = error.what();
    EXPECT_EQ(message.rfind("survey: number overflow parsing '1e999'", 0), 0U) << message;
  }
}

}  // namespace
}  // namespace lprcal
