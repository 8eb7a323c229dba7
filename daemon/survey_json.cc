#include "survey_json.h"

#include <cmath>
#include <cstdint>
#include <limits>
#include <nlohmann/json.hpp>
#include <set>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace lprcal {
namespace {

// ordered_json keeps the fields in the order written here, which is the
// order of the structs: easier to read in the store and on the wire.
using Json = nlohmann::ordered_json;

// Written into every survey, so a survey stored by a later program with a
// changed layout is refused by name rather than misread field by field.
// Version 2 added "ranges"; version 1 surveys (stored before) still read,
// with no per-range results.
constexpr int kFormatVersion = 2;
constexpr int kOldestFormatVersion = 1;

constexpr TransponderStatus kStatuses[] = {
    TransponderStatus::kKnown,     TransponderStatus::kOk,
    TransponderStatus::kPoor,      TransponderStatus::kUnobservable,
    TransponderStatus::kAmbiguous, TransponderStatus::kConflicting};
constexpr RangeUse kRangeUses[] = {RangeUse::kUsed, RangeUse::kUnitError, RangeUse::kOutlier,
                                   RangeUse::kNotLocated, RangeUse::kMultipath};
constexpr TerminationType kTerminations[] = {
    TerminationType::kConvergence, TerminationType::kNoConvergence, TerminationType::kFailure};

// JSON has no NaN or infinity. NaN is "not given" throughout the Survey and
// reads naturally as null; the infinities (a cost that blew up) are rare
// enough to be strings, which keeps them distinct from NaN.
Json number(double value) {
  if (std::isnan(value)) {
    return nullptr;
  }
  if (std::isinf(value)) {
    return value > 0 ? "inf" : "-inf";
  }
  return value;
}

Json to_json(const TransponderResult& t) {
  Json j;
  j["id"] = t.id;
  j["x_m"] = number(t.x_m);
  j["y_m"] = number(t.y_m);
  j["z_m"] = number(t.z_m);
  j["sigma_x_m"] = number(t.sigma_x_m);
  j["sigma_y_m"] = number(t.sigma_y_m);
  j["cov_xy_m2"] = number(t.cov_xy_m2);
  j["error_radius95_m"] = number(t.error_radius95_m);
  j["ranges_used"] = t.ranges_used;
  j["ranges_rejected"] = t.ranges_rejected;
  j["rms_residual_m"] = number(t.rms_residual_m);
  j["status"] = to_string(t.status);
  // Only an ambiguous or conflicting row has a second place; the other rows
  // are written as before, so surveys without one still read in an older
  // program.
  if (t.status == TransponderStatus::kAmbiguous || t.status == TransponderStatus::kConflicting) {
    j["x_alt_m"] = number(t.x_alt_m);
    j["y_alt_m"] = number(t.y_alt_m);
  }
  return j;
}

Json to_json(const PositionResult& p) {
  Json j;
  j["cycle"] = p.cycle;
  j["time_s"] = number(p.time_s);
  j["x_m"] = number(p.x_m);
  j["y_m"] = number(p.y_m);
  j["located"] = p.located;
  return j;
}

Json to_json(const Summary& s) {
  Json j;
  j["termination"] = to_string(s.termination);
  j["message"] = s.message;
  j["objective"] = s.objective;
  j["linear_solver"] = s.linear_solver;
  j["iterations"] = s.iterations;
  j["attempts"] = s.attempts;
  j["initial_cost"] = number(s.initial_cost);
  j["final_cost"] = number(s.final_cost);
  j["start_seconds"] = number(s.start_seconds);
  j["refine_seconds"] = number(s.refine_seconds);
  j["total_seconds"] = number(s.total_seconds);
  j["ranges_total"] = s.ranges_total;
  j["ranges_used"] = s.ranges_used;
  j["ranges_rejected"] = s.ranges_rejected;
  j["cycles_located"] = s.cycles_located;
  j["cycles_total"] = s.cycles_total;
  j["transponders_known"] = s.transponders_known;
  j["transponders_ok"] = s.transponders_ok;
  j["transponders_poor"] = s.transponders_poor;
  j["transponders_unobservable"] = s.transponders_unobservable;
  if (s.transponders_ambiguous > 0) {
    j["transponders_ambiguous"] = s.transponders_ambiguous;
  }
  if (s.transponders_conflicting > 0) {
    j["transponders_conflicting"] = s.transponders_conflicting;
  }
  j["residual_rms_m"] = number(s.residual_rms_m);
  j["variance_factor"] = number(s.variance_factor);
  j["unexplained_cycle_share"] = number(s.unexplained_cycle_share);
  j["ranges_multipath"] = s.ranges_multipath;
  j["calibration"] = s.calibration;
  return j;
}

// The ranges are as many as the drive has, millions for a long drive, so
// they are stored by column: one array per field, the names written once
// instead of once per range (a third of the size of an object per range).
Json to_json(const std::vector<RangeResult>& ranges) {
  Json drive_index = Json::array();
  Json cycle = Json::array();
  Json transponder = Json::array();
  Json residual = Json::array();
  Json use = Json::array();
  for (const RangeResult& r : ranges) {
    drive_index.push_back(r.drive_index);
    cycle.push_back(r.cycle);
    transponder.push_back(r.transponder);
    residual.push_back(number(r.residual_m));
    use.push_back(to_string(r.use));
  }
  Json j;
  j["drive_index"] = std::move(drive_index);
  j["cycle"] = std::move(cycle);
  j["transponder"] = std::move(transponder);
  j["residual_m"] = std::move(residual);
  j["use"] = std::move(use);
  return j;
}

[[noreturn]] void bad(const std::string& path, const std::string& problem) {
  throw std::invalid_argument((path.empty() ? std::string("survey") : path) + ": " + problem);
}

// What a value is, for messages: scalars as written (cut short), containers by kind.
std::string describe(const Json& value) {
  switch (value.type()) {
    case Json::value_t::object:
      return "an object";
    case Json::value_t::array:
      return "an array";
    case Json::value_t::string: {
      std::string text = value.get<std::string>();
      if (text.size() > 40) {
        text = text.substr(0, 40) + "...";
      }
      return "the string '" + text + "'";
    }
    default:
      return value.dump();
  }
}

// Conversions of one value. `path()` names it in messages; it is called only
// on an error, since building a name for each of millions of ranges would
// cost more than reading them.
template <typename Path>
double real_value(const Json& value, const Path& path) {
  if (value.is_number()) {
    return value.get<double>();
  }
  if (value.is_null()) {
    return std::numeric_limits<double>::quiet_NaN();
  }
  if (value.is_string() && value.get<std::string>() == "inf") {
    return std::numeric_limits<double>::infinity();
  }
  if (value.is_string() && value.get<std::string>() == "-inf") {
    return -std::numeric_limits<double>::infinity();
  }
  bad(path(), "expected a number, null, \"inf\" or \"-inf\", got " + describe(value));
}

template <typename Path>
std::int64_t integer_value(const Json& value, const Path& path, std::int64_t min,
                           std::int64_t max) {
  if (value.is_number_unsigned()) {
    const auto v = value.get<std::uint64_t>();
    if (v > static_cast<std::uint64_t>(max)) {
      bad(path(), "out of range, got " + value.dump());
    }
    return static_cast<std::int64_t>(v);
  }
  if (value.is_number_integer()) {
    const auto v = value.get<std::int64_t>();
    if (v < min || v > max) {
      bad(path(), "out of range, got " + value.dump());
    }
    return v;
  }
  bad(path(), "expected an integer, got " + describe(value));
}

template <typename Path>
int int32_value(const Json& value, const Path& path) {
  return static_cast<int>(
      integer_value(value, path, std::numeric_limits<int>::min(), std::numeric_limits<int>::max()));
}

template <typename Path>
std::int64_t int64_value(const Json& value, const Path& path) {
  return integer_value(value, path, std::numeric_limits<std::int64_t>::min(),
                       std::numeric_limits<std::int64_t>::max());
}

template <typename Enum, std::size_t N, typename Path>
Enum name_value(const Json& value, const Path& path, const Enum (&values)[N], const char* what) {
  if (!value.is_string()) {
    bad(path(), "expected a string, got " + describe(value));
  }
  const std::string& text = value.get_ref<const std::string&>();
  for (const Enum candidate : values) {
    if (text == to_string(candidate)) {
      return candidate;
    }
  }
  std::string known;
  for (const Enum candidate : values) {
    known += (known.empty() ? "" : ", ") + std::string(to_string(candidate));
  }
  bad(path(), std::string("unknown ") + what + " '" + text + "' (known: " + known + ")");
}

// The fields of one JSON object, read by name; every field must be read
// exactly once and no other may be present, so a misspelt or stray field is
// an error instead of a silently dropped value.
class Fields {
 public:
  Fields(const Json& object, std::string path) : object_(object), path_(std::move(path)) {
    if (!object_.is_object()) {
      bad(path_, "expected an object, got " + describe(object_));
    }
  }

  std::string path_of(const std::string& key) const {
    return path_.empty() ? key : path_ + "." + key;
  }
  // The name of `key` for the conversions, built only if they fail.
  auto path_to(const std::string& key) const {
    return [this, &key] { return path_of(key); };
  }

  // For fields added within a format version: absent in surveys stored before.
  bool has(const std::string& key) const { return object_.find(key) != object_.end(); }

  const Json& field(const std::string& key) {
    read_.insert(key);
    const auto it = object_.find(key);
    if (it == object_.end()) {
      bad(path_of(key), "missing");
    }
    return *it;
  }

  double real(const std::string& key) { return real_value(field(key), path_to(key)); }
  int int32(const std::string& key) { return int32_value(field(key), path_to(key)); }
  std::int64_t int64(const std::string& key) { return int64_value(field(key), path_to(key)); }

  bool boolean(const std::string& key) {
    const Json& value = field(key);
    if (!value.is_boolean()) {
      bad(path_of(key), "expected true or false, got " + describe(value));
    }
    return value.get<bool>();
  }

  std::string string(const std::string& key) {
    const Json& value = field(key);
    if (!value.is_string()) {
      bad(path_of(key), "expected a string, got " + describe(value));
    }
    return value.get<std::string>();
  }

  const Json& array(const std::string& key) {
    const Json& value = field(key);
    if (!value.is_array()) {
      bad(path_of(key), "expected an array, got " + describe(value));
    }
    return value;
  }

  template <typename Enum, std::size_t N>
  Enum name_of(const std::string& key, const Enum (&values)[N], const char* what) {
    return name_value(field(key), path_to(key), values, what);
  }

  // Call after reading every field.
  void no_others() const {
    for (const auto& [key, value] : object_.items()) {
      if (read_.count(key) == 0) {
        bad(path_of(key), "unknown field");
      }
    }
  }

 private:
  const Json& object_;
  std::string path_;
  std::set<std::string> read_;
};

TransponderResult transponder_from(const Json& value, const std::string& path) {
  Fields f(value, path);
  TransponderResult t;
  t.id = f.int32("id");
  t.x_m = f.real("x_m");
  t.y_m = f.real("y_m");
  t.z_m = f.real("z_m");
  t.sigma_x_m = f.real("sigma_x_m");
  t.sigma_y_m = f.real("sigma_y_m");
  t.cov_xy_m2 = f.real("cov_xy_m2");
  t.error_radius95_m = f.real("error_radius95_m");
  t.ranges_used = f.int32("ranges_used");
  t.ranges_rejected = f.int32("ranges_rejected");
  t.rms_residual_m = f.real("rms_residual_m");
  t.status = f.name_of("status", kStatuses, "status");
  if (f.has("x_alt_m") || f.has("y_alt_m")) {
    t.x_alt_m = f.real("x_alt_m");
    t.y_alt_m = f.real("y_alt_m");
  }
  f.no_others();
  return t;
}

PositionResult position_from(const Json& value, const std::string& path) {
  Fields f(value, path);
  PositionResult p;
  p.cycle = f.int64("cycle");
  p.time_s = f.real("time_s");
  p.x_m = f.real("x_m");
  p.y_m = f.real("y_m");
  p.located = f.boolean("located");
  f.no_others();
  return p;
}

Summary summary_from(const Json& value, const std::string& path) {
  Fields f(value, path);
  Summary s;
  s.termination = f.name_of("termination", kTerminations, "termination");
  s.message = f.string("message");
  s.objective = f.string("objective");
  s.linear_solver = f.string("linear_solver");
  s.iterations = f.int32("iterations");
  s.attempts = f.int32("attempts");
  s.initial_cost = f.real("initial_cost");
  s.final_cost = f.real("final_cost");
  s.start_seconds = f.real("start_seconds");
  s.refine_seconds = f.real("refine_seconds");
  s.total_seconds = f.real("total_seconds");
  s.ranges_total = f.int32("ranges_total");
  s.ranges_used = f.int32("ranges_used");
  s.ranges_rejected = f.int32("ranges_rejected");
  s.cycles_located = f.int32("cycles_located");
  s.cycles_total = f.int32("cycles_total");
  s.transponders_known = f.int32("transponders_known");
  s.transponders_ok = f.int32("transponders_ok");
  s.transponders_poor = f.int32("transponders_poor");
  s.transponders_unobservable = f.int32("transponders_unobservable");
  if (f.has("transponders_ambiguous")) {
    s.transponders_ambiguous = f.int32("transponders_ambiguous");
  }
  if (f.has("transponders_conflicting")) {
    s.transponders_conflicting = f.int32("transponders_conflicting");
  }
  s.residual_rms_m = f.real("residual_rms_m");
  s.variance_factor = f.real("variance_factor");
  s.unexplained_cycle_share = f.real("unexplained_cycle_share");
  if (f.has("ranges_multipath")) {
    s.ranges_multipath = f.int32("ranges_multipath");
  }
  if (f.has("calibration")) {
    s.calibration = f.string("calibration");
  }
  f.no_others();
  return s;
}

// The columns of "ranges": arrays of one length, element i of each is range i.
std::vector<RangeResult> ranges_from(const Json& value, const std::string& path) {
  Fields f(value, path);
  const Json& drive_index = f.array("drive_index");
  const Json& cycle = f.array("cycle");
  const Json& transponder = f.array("transponder");
  const Json& residual = f.array("residual_m");
  const Json& use = f.array("use");
  f.no_others();
  const std::size_t n = drive_index.size();
  for (const auto& [key, column] : {std::pair<const char*, const Json*>{"cycle", &cycle},
                                    {"transponder", &transponder},
                                    {"residual_m", &residual},
                                    {"use", &use}}) {
    if (column->size() != n) {
      bad(f.path_of(key), "has " + std::to_string(column->size()) + " entries, drive_index has " +
                              std::to_string(n));
    }
  }
  std::vector<RangeResult> ranges(n);
  for (std::size_t i = 0; i < n; ++i) {
    const auto at = [&](const char* key) {
      return [&f, &i, key] { return f.path_of(key) + "[" + std::to_string(i) + "]"; };
    };
    RangeResult& r = ranges[i];
    r.drive_index = static_cast<int>(
        integer_value(drive_index[i], at("drive_index"), 0, std::numeric_limits<int>::max()));
    r.cycle = int64_value(cycle[i], at("cycle"));
    r.transponder = int32_value(transponder[i], at("transponder"));
    r.residual_m = real_value(residual[i], at("residual_m"));
    r.use = name_value(use[i], at("use"), kRangeUses, "range use");
  }
  return ranges;
}

}  // namespace

std::string survey_to_json(const Survey& survey) {
  Json j;
  j["format_version"] = kFormatVersion;
  Json transponders = Json::array();
  for (const TransponderResult& t : survey.transponders) {
    transponders.push_back(to_json(t));
  }
  j["transponders"] = std::move(transponders);
  Json trajectory = Json::array();
  for (const PositionResult& p : survey.trajectory) {
    trajectory.push_back(to_json(p));
  }
  j["trajectory"] = std::move(trajectory);
  j["ranges"] = to_json(survey.ranges);
  j["summary"] = to_json(survey.summary);
  Json calibration = Json::array();
  for (const RangeCalibrationResult& r : survey.range_calibration) {
    Json c;
    c["name"] = r.name;
    c["scope"] = r.scope;
    c["value"] = number(r.value);
    c["sigma"] = number(r.sigma);
    c["unit"] = r.unit;
    calibration.push_back(std::move(c));
  }
  j["range_calibration"] = std::move(calibration);
  // Doubles are printed in the shortest form that reads back to the same
  // bits. Invalid UTF-8 in a string (a message quoting a bad input byte)
  // becomes U+FFFD: the default handler would throw and lose the survey.
  return j.dump(-1, ' ', false, Json::error_handler_t::replace);
}

Survey survey_from_json(const std::string& text) {
  Json root;
  try {
    root = Json::parse(text);
  } catch (const Json::exception& error) {
    // parse_error and out_of_range (a number too large for a double) alike;
    // what() starts with "[json.exception.parse_error.101] ": not for users.
    std::string what = error.what();
    const std::size_t end = what.find("] ");
    bad("", end == std::string::npos ? what : what.substr(end + 2));
  }
  Fields f(root, "");
  const std::int64_t version = f.int64("format_version");
  if (version < kOldestFormatVersion || version > kFormatVersion) {
    bad("format_version", "unsupported version " + std::to_string(version) +
                              " (this program reads " + std::to_string(kOldestFormatVersion) +
                              " to " + std::to_string(kFormatVersion) + ")");
  }
  Survey survey;
  const Json& transponders = f.array("transponders");
  survey.transponders.reserve(transponders.size());
  for (std::size_t i = 0; i < transponders.size(); ++i) {
    survey.transponders.push_back(
        transponder_from(transponders[i], "transponders[" + std::to_string(i) + "]"));
  }
  const Json& trajectory = f.array("trajectory");
  survey.trajectory.reserve(trajectory.size());
  for (std::size_t i = 0; i < trajectory.size(); ++i) {
    survey.trajectory.push_back(
        position_from(trajectory[i], "trajectory[" + std::to_string(i) + "]"));
  }
  if (version >= 2) {
    survey.ranges = ranges_from(f.field("ranges"), "ranges");
  }
  survey.summary = summary_from(f.field("summary"), "summary");
  if (f.has("range_calibration")) {
    const Json& calibration = f.array("range_calibration");
    for (std::size_t i = 0; i < calibration.size(); ++i) {
      Fields c(calibration[i], "range_calibration[" + std::to_string(i) + "]");
      RangeCalibrationResult r;
      r.name = c.string("name");
      r.scope = c.string("scope");
      r.value = c.real("value");
      r.sigma = c.real("sigma");
      r.unit = c.string("unit");
      c.no_others();
      survey.range_calibration.push_back(r);
    }
  }
  f.no_others();
  return survey;
}

}  // namespace lprcal
