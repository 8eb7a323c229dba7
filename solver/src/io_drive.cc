// Readers of the CSV formats of docs/formats.md: the drive, the truth files
// and the transponder table. Both share one strict CSV dialect, so its reader lives here once:
// comment and blank lines skipped, CRLF accepted, fields trimmed, numbers
// parsed with std::from_chars so that "12abc" or "0x1f" never pass as numbers.

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <optional>
#include <string>
#include <string_view>
#include <system_error>
#include <unordered_map>
#include <vector>

#include "lprcal/drive.h"
#include "lprcal/error.h"
#include "lprcal/io.h"
#include "lprcal/survey.h"
#include "lprcal/trajectory.h"

namespace lprcal {
namespace {

constexpr std::string_view kBlanks = " \t";
constexpr std::string_view kUtf8Bom = "\xEF\xBB\xBF";
constexpr std::int64_t kMaxId = std::numeric_limits<std::int32_t>::max();
constexpr std::int64_t kMaxErrorCode = std::numeric_limits<int>::max();

std::string_view trim(std::string_view text) {
  const std::size_t begin = text.find_first_not_of(kBlanks);
  if (begin == std::string_view::npos) {
    return {};
  }
  const std::size_t end = text.find_last_not_of(kBlanks);
  return text.substr(begin, end - begin + 1);
}

// Input text quoted in a message. A garbage field (a binary file read by
// mistake) must not turn the one-line message into a screenful.
std::string quoted(std::string_view text) {
  constexpr std::size_t kMaxShown = 40;
  std::string result;
  result.reserve(kMaxShown + 5);
  result += '\'';
  result.append(text.substr(0, kMaxShown));
  if (text.size() > kMaxShown) {
    result += "...";
  }
  result += '\'';
  return result;
}

struct CsvLine {
  int number = 0;  // 1-based line in the file
  std::string_view text;
};

// Hands out the lines that carry data, skipping comments and blank lines.
class CsvLines {
 public:
  explicit CsvLines(std::string_view text) : rest_(text) {
    // Spreadsheet exports often start with a byte order mark; without this
    // the first column would be named "\xEF\xBB\xBFcycle" and go missing.
    if (rest_.starts_with(kUtf8Bom)) {
      rest_.remove_prefix(kUtf8Bom.size());
    }
  }

  bool next(CsvLine* line) {
    while (!exhausted_) {
      const std::size_t newline = rest_.find('\n');
      std::string_view text = rest_.substr(0, newline);
      if (newline == std::string_view::npos) {
        exhausted_ = true;
      } else {
        rest_.remove_prefix(newline + 1);
      }
      ++number_;
      if (text.ends_with('\r')) {
        text.remove_suffix(1);
      }
      const std::string_view content = trim(text);
      if (content.empty() || content.front() == '#') {
        continue;
      }
      line->number = number_;
      line->text = text;
      return true;
    }
    return false;
  }

 private:
  std::string_view rest_;
  int number_ = 0;
  bool exhausted_ = false;
};

// Fields are appended to a reused vector: a drive has millions of rows and
// one allocation per row would dominate the parse.
void split_fields(std::string_view text, std::vector<std::string_view>* fields) {
  fields->clear();
  while (true) {
    const std::size_t comma = text.find(',');
    fields->push_back(trim(text.substr(0, comma)));
    if (comma == std::string_view::npos) {
      return;
    }
    text.remove_prefix(comma + 1);
  }
}

class CsvHeader {
 public:
  CsvHeader(const std::string& source, const CsvLine& line) : line_(line.number) {
    std::vector<std::string_view> fields;
    split_fields(line.text, &fields);
    for (std::size_t i = 0; i < fields.size(); ++i) {
      if (fields[i].empty()) {
        throw InputError(source, line_, "",
                         "column " + std::to_string(i + 1) + " of the header has no name");
      }
      if (index_of(fields[i])) {
        throw InputError(source, line_, std::string(fields[i]),
                         "column appears twice in the header");
      }
      columns_.emplace_back(fields[i]);
    }
  }

  int line() const { return line_; }
  std::size_t size() const { return columns_.size(); }

  std::optional<std::size_t> index_of(std::string_view name) const {
    for (std::size_t i = 0; i < columns_.size(); ++i) {
      if (columns_[i] == name) {
        return i;
      }
    }
    return std::nullopt;
  }

  std::size_t require(const std::string& source, const std::string& name) const {
    const std::optional<std::size_t> index = index_of(name);
    if (!index) {
      throw InputError(source, line_, name, "required column is missing from the header");
    }
    return *index;
  }

 private:
  int line_ = 0;
  std::vector<std::string> columns_;
};

// The fields of one data row, with conversions that throw an InputError
// naming this row and the column on any value that does not fit.
class CsvRow {
 public:
  CsvRow(const std::string& source, const CsvHeader& header) : source_(source), header_(header) {}

  void assign(const CsvLine& line) {
    line_ = line.number;
    split_fields(line.text, &fields_);
    if (fields_.size() != header_.size()) {
      throw InputError(source_, line_, "",
                       "expected " + std::to_string(header_.size()) +
                           " fields as in the header (line " + std::to_string(header_.line()) +
                           "), got " + std::to_string(fields_.size()));
    }
  }

  int line() const { return line_; }
  std::string_view text(std::size_t column) const { return fields_[column]; }

  std::int64_t integer(std::size_t column, const std::string& field, std::int64_t min,
                       std::int64_t max) const {
    const std::string_view text = fields_[column];
    if (text.empty()) {
      fail(field, "missing value");
    }
    std::int64_t value = 0;
    const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
    if (error == std::errc::result_out_of_range) {
      fail(field, "integer out of range, got " + quoted(text));
    }
    if (error != std::errc() || end != text.data() + text.size()) {
      fail(field, "expected an integer, got " + quoted(text));
    }
    if (value < min || value > max) {
      fail(field, range_problem(min, max) + ", got " + quoted(text));
    }
    return value;
  }

  double finite(std::size_t column, const std::string& field) const {
    const std::string_view text = fields_[column];
    if (text.empty()) {
      fail(field, "missing value");
    }
    double value = 0.0;
    const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
    // Out of range means overflow to infinity or underflow to zero; both are
    // nonsense for a measurement in metres, seconds or dB.
    if (error == std::errc::result_out_of_range) {
      fail(field, "number out of range, got " + quoted(text));
    }
    if (error != std::errc() || end != text.data() + text.size()) {
      fail(field, "expected a number, got " + quoted(text));
    }
    if (!std::isfinite(value)) {
      fail(field, "expected a finite number, got " + quoted(text));
    }
    return value;
  }

  // An empty field means "not given" in the optional columns.
  double finite_or_not_given(std::size_t column, const std::string& field) const {
    return fields_[column].empty() ? kNotGiven : finite(column, field);
  }

  [[noreturn]] void fail(const std::string& field, const std::string& problem) const {
    throw InputError(source_, line_, field, problem);
  }

 private:
  static std::string range_problem(std::int64_t min, std::int64_t max) {
    if (max == std::numeric_limits<std::int64_t>::max()) {
      return "must be >= " + std::to_string(min);
    }
    return "must be between " + std::to_string(min) + " and " + std::to_string(max);
  }

  const std::string& source_;
  const CsvHeader& header_;
  int line_ = 0;
  std::vector<std::string_view> fields_;
};

// Where each key of a file was first listed, so that a key listed twice is
// refused with both lines named.
class FirstListing {
 public:
  void require_new(std::int64_t key, const std::string& field, const std::string& what,
                   const CsvRow& row) {
    const auto [it, inserted] = lines_.try_emplace(key, row.line());
    if (!inserted) {
      row.fail(field, what + " " + std::to_string(key) + " appears twice (first on line " +
                          std::to_string(it->second) + ")");
    }
  }

 private:
  std::unordered_map<std::int64_t, int> lines_;
};

struct CycleTransponder {
  std::int64_t cycle;
  int transponder;
  bool operator==(const CycleTransponder&) const = default;
};

struct CycleTransponderHash {
  std::size_t operator()(const CycleTransponder& key) const {
    // libstdc++ hashes integers to themselves; mixing the cycle with a large
    // odd constant keeps neighbouring cycles from colliding bucket-wise.
    const auto cycle = static_cast<std::uint64_t>(key.cycle);
    const auto transponder = static_cast<std::uint32_t>(key.transponder);
    return std::hash<std::uint64_t>()((cycle * 0x9E3779B97F4A7C15ULL) ^ transponder);
  }
};

const std::string kTransponder = "transponder";
const std::string kRange = "range_m";
const std::string kCycle = "cycle";
const std::string kTime = "time_s";
const std::string kLevel = "level_db";
const std::string kErrorCode = "error_code";
const std::string kX = "x_m";
const std::string kY = "y_m";
const std::string kZ = "z_m";
const std::string kSigmaX = "sigma_x_m";
const std::string kSigmaY = "sigma_y_m";
const std::string kRadius = "error_radius95_m";
const std::string kUsed = "ranges_used";
const std::string kRejected = "ranges_rejected";
const std::string kRms = "rms_residual_m";
const std::string kStatus = "status";
const std::string kXAlt = "x_alt_m";
const std::string kYAlt = "y_alt_m";
const std::string kDistance = "distance_m";
const std::string kHeadingChange = "heading_change_rad";

}  // namespace

Drive parse_drive_csv(const std::string& text, const std::string& source_name) {
  CsvLines lines(text);
  CsvLine line;
  if (!lines.next(&line)) {
    throw InputError(source_name, 0, "", "drive has no ranges");
  }
  const CsvHeader header(source_name, line);
  const std::size_t transponder_column = header.require(source_name, kTransponder);
  const std::size_t range_column = header.require(source_name, kRange);
  // Without a cycle column the drive is asynchronous: every range has its own
  // instant, so time_s is then required.
  const std::optional<std::size_t> cycle_column = header.index_of(kCycle);
  const std::optional<std::size_t> time_column = header.index_of(kTime);
  if (!cycle_column && !time_column) {
    throw InputError(source_name, header.line(), kCycle,
                     "required column is missing from the header (an asynchronous drive gives "
                     "time_s instead)");
  }
  const std::optional<std::size_t> level_column = header.index_of(kLevel);
  const std::optional<std::size_t> error_code_column = header.index_of(kErrorCode);

  Drive drive;
  drive.source = source_name;
  drive.has_time = time_column.has_value();
  drive.has_cycle = cycle_column.has_value();
  drive.has_level = level_column.has_value();
  drive.has_error_code = error_code_column.has_value();

  // First line of every (cycle, transponder) pair: the unit reports each
  // transponder at most once per antenna position.
  std::unordered_map<CycleTransponder, int, CycleTransponderHash> first_line;
  // Rehashing a growing map dominated the parse of long drives; the line
  // count is a cheap upper bound of the number of ranges.
  const auto line_count = static_cast<std::size_t>(std::count(text.begin(), text.end(), '\n'));
  if (cycle_column) {
    first_line.reserve(line_count + 1);
  }
  drive.ranges.reserve(line_count + 1);
  CsvRow row(source_name, header);
  while (lines.next(&line)) {
    row.assign(line);
    RangeMeasurement range;
    range.source_line = row.line();
    range.transponder = static_cast<int>(row.integer(transponder_column, kTransponder, 0, kMaxId));
    if (cycle_column) {
      range.cycle = row.integer(*cycle_column, kCycle, std::numeric_limits<std::int64_t>::min(),
                                std::numeric_limits<std::int64_t>::max());
      if (time_column) {
        range.time_s = row.finite_or_not_given(*time_column, kTime);
      }
    } else {
      range.time_s = row.finite(*time_column, kTime);
      range.cycle = static_cast<std::int64_t>(drive.ranges.size());
    }
    if (level_column) {
      range.level_db = row.finite_or_not_given(*level_column, kLevel);
    }
    if (error_code_column) {
      range.error_code =
          static_cast<int>(row.integer(*error_code_column, kErrorCode, 0, kMaxErrorCode));
    }
    range.range_m = row.finite(range_column, kRange);
    // A range the unit rejected is kept for the report, and such units write
    // 0 for "no echo"; an accepted range of 0 m cannot be a measurement.
    if (range.error_code == 0 && range.range_m <= 0.0) {
      row.fail(kRange, "must be > 0 m, got " + quoted(row.text(range_column)));
    }
    if (range.range_m < 0.0) {
      row.fail(kRange, "must be >= 0 m, got " + quoted(row.text(range_column)));
    }

    if (cycle_column) {
      const auto [it, inserted] =
          first_line.try_emplace(CycleTransponder{range.cycle, range.transponder}, row.line());
      if (!inserted) {
        row.fail(kTransponder, "transponder " + std::to_string(range.transponder) +
                                   " appears twice in cycle " + std::to_string(range.cycle) +
                                   " (first on line " + std::to_string(it->second) + ")");
      }
    }
    drive.ranges.push_back(range);
  }
  if (drive.ranges.empty()) {
    throw InputError(source_name, 0, "", "drive has no ranges");
  }
  if (!drive.has_cycle) {
    // Logs merged from several buffers jump back in time; the rows are
    // genuine, so they are put in order rather than refused. Equal times keep
    // their file order.
    std::stable_sort(
        drive.ranges.begin(), drive.ranges.end(),
        [](const RangeMeasurement& a, const RangeMeasurement& b) { return a.time_s < b.time_s; });
    for (std::size_t i = 0; i < drive.ranges.size(); ++i) {
      drive.ranges[i].cycle = static_cast<std::int64_t>(i);
    }
  }
  return drive;
}

Drive read_drive_csv(const std::string& path) {
  return parse_drive_csv(read_file(path), path);
}

std::vector<TruePosition> read_truth_csv(const std::string& path) {
  const std::string text = read_file(path);
  CsvLines lines(text);
  CsvLine line;
  if (!lines.next(&line)) {
    throw InputError(path, 0, "", "file has no positions");
  }
  const CsvHeader header(path, line);
  // The first column tells which of the two truth files this is.
  const bool per_cycle = header.index_of(kCycle) == std::optional<std::size_t>(0);
  if (!per_cycle && header.index_of(kTransponder) != std::optional<std::size_t>(0)) {
    throw InputError(path, header.line(), "",
                     "not a truth file: the first column must be 'transponder' or 'cycle'");
  }
  const std::string& key_name = per_cycle ? kCycle : kTransponder;
  const std::int64_t key_min = per_cycle ? std::numeric_limits<std::int64_t>::min() : 0;
  const std::int64_t key_max = per_cycle ? std::numeric_limits<std::int64_t>::max() : kMaxId;
  const std::size_t x_column = header.require(path, kX);
  const std::size_t y_column = header.require(path, kY);
  const std::optional<std::size_t> time_column = per_cycle ? header.index_of(kTime) : std::nullopt;

  std::vector<TruePosition> positions;
  FirstListing first_listing;
  CsvRow row(path, header);
  while (lines.next(&line)) {
    row.assign(line);
    TruePosition position;
    position.key = row.integer(0, key_name, key_min, key_max);
    if (time_column) {
      position.time_s = row.finite_or_not_given(*time_column, kTime);
    }
    position.x_m = row.finite(x_column, kX);
    position.y_m = row.finite(y_column, kY);
    first_listing.require_new(position.key, key_name, key_name, row);
    positions.push_back(position);
  }
  if (positions.empty()) {
    throw InputError(path, 0, "", "file has no positions");
  }
  return positions;
}

std::vector<TransponderResult> parse_table_csv(const std::string& text,
                                               const std::string& source_name) {
  CsvLines lines(text);
  CsvLine line;
  if (!lines.next(&line)) {
    throw InputError(source_name, 0, "", "table has no transponders");
  }
  const CsvHeader header(source_name, line);
  const std::size_t id_column = header.require(source_name, kTransponder);
  const std::size_t x_column = header.require(source_name, kX);
  const std::size_t y_column = header.require(source_name, kY);
  const std::optional<std::size_t> status_column = header.index_of(kStatus);
  const std::optional<std::size_t> used_column = header.index_of(kUsed);
  const std::optional<std::size_t> rejected_column = header.index_of(kRejected);
  struct OptionalReal {
    const std::string& name;
    double TransponderResult::*member;
  };
  const OptionalReal reals[] = {{kZ, &TransponderResult::z_m},
                                {kSigmaX, &TransponderResult::sigma_x_m},
                                {kSigmaY, &TransponderResult::sigma_y_m},
                                {kRadius, &TransponderResult::error_radius95_m},
                                {kRms, &TransponderResult::rms_residual_m},
                                {kXAlt, &TransponderResult::x_alt_m},
                                {kYAlt, &TransponderResult::y_alt_m}};

  std::vector<TransponderResult> rows;
  FirstListing first_listing;
  CsvRow row(source_name, header);
  while (lines.next(&line)) {
    row.assign(line);
    TransponderResult t;
    t.id = static_cast<int>(row.integer(id_column, kTransponder, 0, kMaxId));
    t.x_m = row.finite_or_not_given(x_column, kX);
    t.y_m = row.finite_or_not_given(y_column, kY);
    if (std::isnan(t.x_m) != std::isnan(t.y_m)) {
      row.fail(std::isnan(t.x_m) ? kX : kY, "missing value (x_m and y_m are given together)");
    }
    for (const OptionalReal& real : reals) {
      if (const std::optional<std::size_t> column = header.index_of(real.name)) {
        t.*real.member = row.finite_or_not_given(*column, real.name);
      }
    }
    if (used_column) {
      t.ranges_used = static_cast<int>(row.integer(*used_column, kUsed, 0, kMaxId));
    }
    if (rejected_column) {
      t.ranges_rejected = static_cast<int>(row.integer(*rejected_column, kRejected, 0, kMaxId));
    }
    // Without a status column a row with a position is taken as usable.
    t.status = std::isnan(t.x_m) ? TransponderStatus::kUnobservable : TransponderStatus::kOk;
    if (status_column) {
      const std::string_view name = row.text(*status_column);
      bool known = false;
      for (const TransponderStatus status :
           {TransponderStatus::kKnown, TransponderStatus::kOk, TransponderStatus::kPoor,
            TransponderStatus::kUnobservable, TransponderStatus::kAmbiguous,
            TransponderStatus::kConflicting}) {
        if (name == to_string(status)) {
          t.status = status;
          known = true;
        }
      }
      if (!known) {
        row.fail(kStatus, "expected known, ok, poor, unobservable, ambiguous or conflicting, got " +
                              quoted(name));
      }
    }
    // The second candidate belongs to an ambiguous or conflicting row, and
    // such a row has one: a reader must never take one of two places for a
    // survey.
    const bool two_places =
        t.status == TransponderStatus::kAmbiguous || t.status == TransponderStatus::kConflicting;
    const bool has_alternative = !std::isnan(t.x_alt_m) || !std::isnan(t.y_alt_m);
    if (std::isnan(t.x_alt_m) != std::isnan(t.y_alt_m)) {
      row.fail(std::isnan(t.x_alt_m) ? kXAlt : kYAlt,
               "missing value (x_alt_m and y_alt_m are given together)");
    }
    if (two_places && (!has_alternative || std::isnan(t.x_m))) {
      row.fail(has_alternative ? kX : kXAlt,
               t.status == TransponderStatus::kAmbiguous
                   ? "an ambiguous row gives both candidates, x_m,y_m and x_alt_m,y_alt_m"
                   : "a conflicting row gives both places, x_m,y_m and x_alt_m,y_alt_m");
    }
    if (!two_places && has_alternative) {
      row.fail(kXAlt, "only an ambiguous or conflicting row has a second place, this one is " +
                          std::string(to_string(t.status)));
    }
    first_listing.require_new(t.id, kTransponder, "transponder", row);
    rows.push_back(t);
  }
  if (rows.empty()) {
    throw InputError(source_name, 0, "", "table has no transponders");
  }
  return rows;
}

std::vector<TransponderResult> read_table_csv(const std::string& path) {
  return parse_table_csv(read_file(path), path);
}

std::vector<TransponderPrior> parse_prior_csv(const std::string& text,
                                              const std::string& source_name,
                                              std::vector<std::string>* notes) {
  // The table's own rules first (columns, statuses, candidates); then, row by
  // row in the same order, what a prior needs on top: its sigmas.
  const std::vector<TransponderResult> rows = parse_table_csv(text, source_name);
  CsvLines lines(text);
  CsvLine line;
  lines.next(&line);
  const CsvHeader header(source_name, line);
  for (const std::string* name : {&kSigmaX, &kSigmaY, &kStatus}) {
    header.require(source_name, *name);
  }
  std::vector<TransponderPrior> priors;
  CsvRow row(source_name, header);
  for (const TransponderResult& t : rows) {
    lines.next(&line);
    row.assign(line);
    if (t.status == TransponderStatus::kAmbiguous || t.status == TransponderStatus::kConflicting ||
        t.status == TransponderStatus::kUnobservable) {
      if (notes != nullptr) {
        notes->push_back(source_name + ":" + std::to_string(row.line()) + ": transponder " +
                         std::to_string(t.id) + " is " + to_string(t.status) +
                         " there: no prior for it");
      }
      continue;
    }
    if (std::isnan(t.x_m)) {
      row.fail(kX, "missing value (a prior needs the position)");
    }
    // A sigma of 0 is how the table writes a coordinate its survey held
    // exactly (a known row, or the known axis of a partly known one): it is
    // held exactly again, so the earlier frame carries over unchanged.
    for (const auto& [value, field] :
         {std::pair{t.sigma_x_m, &kSigmaX}, std::pair{t.sigma_y_m, &kSigmaY}}) {
      if (std::isnan(value)) {
        row.fail(*field, "missing value (a prior needs its sigma)");
      }
      if (!(value >= 0.0)) {
        row.fail(*field, "a prior's sigma must be >= 0 m (0: held exactly), got " +
                             quoted(row.text(*header.index_of(*field))));
      }
    }
    priors.push_back(
        TransponderPrior{t.id, t.x_m, t.y_m, t.sigma_x_m, t.sigma_y_m, source_name, row.line()});
  }
  return priors;
}

std::vector<TransponderPrior> read_prior_csv(const std::string& path,
                                             std::vector<std::string>* notes) {
  return parse_prior_csv(read_file(path), path, notes);
}

Odometry parse_odometry_csv(const std::string& text, const std::string& source_name) {
  CsvLines lines(text);
  CsvLine line;
  if (!lines.next(&line)) {
    throw InputError(source_name, 0, "", "odometry has no rows");
  }
  const CsvHeader header(source_name, line);
  const std::size_t time_column = header.require(source_name, kTime);
  const std::size_t distance_column = header.require(source_name, kDistance);
  const std::size_t heading_column = header.require(source_name, kHeadingChange);
  Odometry odometry;
  odometry.source = source_name;
  CsvRow row(source_name, header);
  while (lines.next(&line)) {
    row.assign(line);
    OdometryStep step;
    step.source_line = row.line();
    step.time_s = row.finite(time_column, kTime);
    step.distance_m = row.finite(distance_column, kDistance);
    if (step.distance_m < 0.0) {
      row.fail(kDistance, "must be >= 0 m, got " + quoted(row.text(distance_column)));
    }
    step.heading_change_rad = row.finite(heading_column, kHeadingChange);
    // A step turns less than half a revolution; more is a unit mix-up (degrees).
    if (std::abs(step.heading_change_rad) > std::numbers::pi) {
      row.fail(kHeadingChange, "must be within +-pi rad, got " + quoted(row.text(heading_column)));
    }
    odometry.steps.push_back(step);
  }
  if (odometry.steps.empty()) {
    throw InputError(source_name, 0, "", "odometry has no rows");
  }
  // Merged logs jump back in time; the rows are genuine, so they are sorted.
  std::stable_sort(
      odometry.steps.begin(), odometry.steps.end(),
      [](const OdometryStep& a, const OdometryStep& b) { return a.time_s < b.time_s; });
  for (std::size_t i = 1; i < odometry.steps.size(); ++i) {
    if (odometry.steps[i].time_s == odometry.steps[i - 1].time_s) {
      throw InputError(source_name, odometry.steps[i].source_line, kTime,
                       "time appears twice (also on line " +
                           std::to_string(odometry.steps[i - 1].source_line) +
                           "): a step needs its own instant");
    }
  }
  return odometry;
}

Odometry read_odometry_csv(const std::string& path) {
  return parse_odometry_csv(read_file(path), path);
}

std::vector<AlignmentPoint> parse_alignment_csv(const std::string& text,
                                                const std::string& source_name) {
  CsvLines lines(text);
  CsvLine line;
  if (!lines.next(&line)) {
    throw InputError(source_name, 0, "", "file has no points");
  }
  const CsvHeader header(source_name, line);
  const std::size_t id_column = header.require(source_name, kTransponder);
  const std::size_t x_column = header.require(source_name, kX);
  const std::size_t y_column = header.require(source_name, kY);
  std::vector<AlignmentPoint> points;
  FirstListing first_listing;
  CsvRow row(source_name, header);
  while (lines.next(&line)) {
    row.assign(line);
    AlignmentPoint point;
    point.source_line = row.line();
    point.id = static_cast<int>(row.integer(id_column, kTransponder, 0, kMaxId));
    point.x_m = row.finite(x_column, kX);
    point.y_m = row.finite(y_column, kY);
    first_listing.require_new(point.id, kTransponder, "transponder", row);
    points.push_back(point);
  }
  if (points.empty()) {
    throw InputError(source_name, 0, "", "file has no points");
  }
  return points;
}

std::vector<AlignmentPoint> read_alignment_csv(const std::string& path) {
  return parse_alignment_csv(read_file(path), path);
}

}  // namespace lprcal
